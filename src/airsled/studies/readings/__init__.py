"""``airsled readings``: which readings of the paper its results depend on."""
