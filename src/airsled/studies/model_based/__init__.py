"""``airsled model-based``: *plan*, *Dyna*, PID and LQR beside the paper's model-free variants,
on the ideal and realistic models and on a rig with a force no profile can represent
(docs/model_based.md)."""
