"""The running monitor: configuration, one channel's chain, the rig, the daemon, replay, demo."""
