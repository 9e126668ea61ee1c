"""`duckiefollow dolo eval`: an exported DOLO model scored on dataset splits (onnxruntime, no torch)."""
