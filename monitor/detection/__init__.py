"""Detection: thresholds profiles, learned baselines, levels, sensor health and the detector."""
