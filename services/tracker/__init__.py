"""Leader trackers: pure estimators (one per mode) behind one thin bus node."""
