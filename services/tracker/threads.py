"""How many threads a tracker mode may use: its ``threads`` group in defaults.yaml.

The machine is shared with the sim, the lane detector and the other trackers,
so each mode says how much of it it takes. OpenCV's pool is process-wide and
the node sets it before the mode starts; onnxruntime's is per inference
session, so a neural mode builds its session with ``onnx_session_options``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Threads:
    opencv: int = 1  # cv2.setNumThreads
    onnx_intra_op: int = 1  # onnxruntime SessionOptions.intra_op_num_threads

    @classmethod
    def from_params(cls, group: dict | None) -> "Threads":
        group = dict(group or {})
        unknown = set(group) - {"opencv", "onnx_intra_op"}
        if unknown:
            raise ValueError(f"threads.{', threads.'.join(sorted(unknown))}: unknown (known: opencv, onnx_intra_op)")
        threads = cls(**{k: int(v) for k, v in group.items()})
        if threads.opencv < 0 or threads.onnx_intra_op < 0:
            raise ValueError(f"thread counts must not be negative, got {threads}")
        return threads

    def apply_opencv(self) -> None:
        import cv2  # every mode so far uses OpenCV; imported here so this module stays light

        cv2.setNumThreads(self.opencv)

    def onnx_session_options(self):
        """onnxruntime.SessionOptions with this many intra-op threads (0: onnxruntime picks)."""
        import onnxruntime  # only a neural mode needs it

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = self.onnx_intra_op
        return options
