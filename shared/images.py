"""Camera messages to pixels: a bgr8 or JPEG Image as a numpy array.

JPEG needs OpenCV, which shared/ must not require (the sim's environment
imports shared/ too), so it is imported only when a JPEG frame comes.
"""

from __future__ import annotations

import numpy as np

from shared import schema


class FrameError(ValueError):
    pass


def to_bgr(image: schema.Image) -> np.ndarray:
    """(height, width, 3) uint8 BGR; FrameError for a JPEG that does not decode
    to the size the message claims."""
    if image.encoding == "bgr8":
        # The schema has already checked the byte count against width x height.
        return np.frombuffer(image.data, dtype=np.uint8).reshape(image.height, image.width, 3)
    import cv2

    decoded = cv2.imdecode(np.frombuffer(image.data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:
        raise FrameError(f"frame {image.seq}: JPEG does not decode")
    if decoded.shape[:2] != (image.height, image.width):
        raise FrameError(f"frame {image.seq}: JPEG is {decoded.shape[1]}x{decoded.shape[0]}, "
                         f"message says {image.width}x{image.height}")
    return decoded
