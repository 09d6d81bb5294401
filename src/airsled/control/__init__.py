"""Controllers planned on a rig model: the latency-aware DP, PID and LQR (docs/control.md)."""
