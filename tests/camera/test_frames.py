"""Images to frame messages and back: every encoding, and every way a frame can be bad."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm.camera.frames import FrameError, check_image, frame_fields, frame_image
from swarm.messages import Frame, decode, encode


def _image(channels: int = 1, width: int = 64, height: int = 48) -> np.ndarray:
    rng = np.random.default_rng(0)
    shape = (height, width) if channels == 1 else (height, width, channels)
    img = rng.integers(20, 28, size=shape, dtype=np.uint8)  # a dim floor with sensor noise
    img[10:20, 30:40] = 250  # one bright block, so lossy codecs keep something to compare
    return img


def _frame(image: np.ndarray, encoding: str) -> Frame:
    return Frame(seq=0, t=1.0, cam="cam0", index=3, stamp=1.0, **frame_fields(image, encoding))


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("encoding", ["raw", "png"])
def test_lossless_encodings_round_trip_exactly(channels: int, encoding: str) -> None:
    image = _image(channels)
    msg = decode(Frame, encode(_frame(image, encoding)))
    assert (msg.width, msg.height, msg.channels) == (64, 48, channels)
    np.testing.assert_array_equal(frame_image(msg), image)


@pytest.mark.parametrize("channels", [1, 3])
def test_jpeg_round_trip_is_close(channels: int) -> None:
    image = _image(channels)
    msg = _frame(image, "jpeg")
    assert len(msg.data) < image.size  # compressed
    back = frame_image(msg)
    assert back.shape == image.shape and back.dtype == np.uint8
    assert np.abs(back.astype(int) - image.astype(int)).mean() < 6.0
    assert back[15, 35].min() > 200  # the bright block survives


def test_garbage_jpeg_data_is_a_frame_error() -> None:
    msg = dataclasses.replace(_frame(_image(), "jpeg"), data=b"\xff\xd8 garbage, not a jpeg")
    with pytest.raises(FrameError, match="does not decode"):
        frame_image(msg)


def test_a_compressed_image_of_another_size_is_a_frame_error() -> None:
    msg = dataclasses.replace(_frame(_image(), "png"), width=65)
    with pytest.raises(FrameError, match="64x48 px, the frame says 65x48"):
        frame_image(msg)


def test_check_image_rejects_what_the_tracker_cannot_use() -> None:
    check_image(_image(), (64, 48))
    for bad, error in [
        ("not an array", "numpy image"),
        (np.zeros((4, 4), dtype=np.float32), "uint8"),
        (np.zeros((4, 4, 2), dtype=np.uint8), "shape"),
        (np.zeros((4,), dtype=np.uint8), "shape"),
        (np.zeros((0, 4), dtype=np.uint8), "empty"),
    ]:
        with pytest.raises(FrameError, match=error):
            check_image(bad)
    with pytest.raises(FrameError, match="expected 32x48"):
        check_image(_image(), (32, 48))


def test_unknown_encoding_is_refused() -> None:
    with pytest.raises(ValueError, match="encoding"):
        frame_fields(_image(), "bmp")
