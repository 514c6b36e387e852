"""Camera frames on the bus: images to :class:`~swarm.messages.Frame` fields and back.

Images are uint8 numpy arrays, ``(height, width)`` for mono or ``(height, width, 3)`` in BGR
order (OpenCV's). Compressed frames are decoded here, on the receiver's own thread, never in a
bus callback.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from swarm.messages import FRAME_ENCODINGS, Frame


class FrameError(ValueError):
    """An image or frame that cannot be processed (empty, wrong size or type, undecodable)."""


def check_image(image: Any, size: tuple[int, int] | None = None) -> NDArray[np.uint8]:
    """Return ``image`` if it is a non-empty uint8 mono or BGR image, else raise FrameError.

    ``size``: the expected ``(width, height)`` [px], checked when given.
    """
    if not isinstance(image, np.ndarray):
        raise FrameError(f"expected a numpy image (numpy array), got {type(image).__name__}")
    if image.ndim not in (2, 3):
        raise FrameError(
            f"expected mono (H, W) or BGR (H, W, 3), got {image.ndim} dimensions, "
            f"shape {image.shape}"
        )
    if image.ndim == 3 and image.shape[2] != 3:
        raise FrameError(
            f"a colour image must have 3 channels (BGR), got {image.shape[2]}: shape {image.shape}"
        )
    if image.size == 0:
        raise FrameError(f"empty image: shape {image.shape}")
    if image.dtype != np.uint8:
        raise FrameError(f"expected a uint8 image, got {image.dtype}")
    if size is not None and (image.shape[1], image.shape[0]) != size:
        raise FrameError(
            f"image is {image.shape[1]}x{image.shape[0]} px, expected {size[0]}x{size[1]}"
        )
    return image


def frame_fields(
    image: NDArray[np.uint8], encoding: str = "raw", quality: int = 90
) -> dict[str, Any]:
    """The ``width, height, channels, encoding, data`` fields of a frame holding ``image``.

    ``quality``: JPEG quality [1..100] (``jpeg`` only).
    """
    image = check_image(image)
    if encoding not in FRAME_ENCODINGS:
        raise ValueError(f"encoding must be one of {', '.join(FRAME_ENCODINGS)}: {encoding!r}")
    height, width = image.shape[:2]
    channels = 1 if image.ndim == 2 else image.shape[2]
    if encoding == "raw":
        data = np.ascontiguousarray(image).tobytes()
    else:
        params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if encoding == "jpeg" else []
        ok, buf = cv2.imencode(f".{encoding}", image, params)
        if not ok:
            raise FrameError(f"OpenCV could not encode the image as {encoding}")
        data = buf.tobytes()
    return {
        "width": width,
        "height": height,
        "channels": channels,
        "encoding": encoding,
        "data": data,
    }


def frame_image(frame: Frame) -> NDArray[np.uint8]:
    """The image a frame carries; raise FrameError if its data does not decode to its size."""
    shape: tuple[int, ...] = (frame.height, frame.width)
    if frame.channels == 3:
        shape = (*shape, 3)
    if frame.encoding == "raw":
        expected = int(np.prod(shape))
        if len(frame.data) != expected:
            raise FrameError(f"raw frame of {len(frame.data)} bytes, expected {expected}")
        return np.frombuffer(frame.data, dtype=np.uint8).reshape(shape)
    flag = cv2.IMREAD_GRAYSCALE if frame.channels == 1 else cv2.IMREAD_COLOR
    image = cv2.imdecode(np.frombuffer(frame.data, dtype=np.uint8), flag)
    if image is None:
        raise FrameError(f"{frame.encoding} data of {len(frame.data)} bytes does not decode")
    if image.shape != shape:
        raise FrameError(
            f"{frame.encoding} image is {image.shape[1]}x{image.shape[0]} px, the frame says "
            f"{frame.width}x{frame.height}"
        )
    return image.astype(np.uint8, copy=False)
