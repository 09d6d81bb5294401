"""``airsled reproduce``: the paper's studies regenerated in one command, each claim checked."""
