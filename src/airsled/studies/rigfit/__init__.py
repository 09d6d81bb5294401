"""``airsled rig-fit``: the realistic model's assumed values measured against Table 2."""
