"""What an image file says about itself without being decoded: its frame size, and
whether a PNG ends where PNG files end.

Building a place set checks every listed file before any pixel is decoded or cached
(:func:`vprbench.data.reader.probe`). The checks here cost a header read and a few
bytes from the end of the file:

- :func:`frame_size`: ``(width, height)`` from the header (Pillow reads it lazily;
  None for a format Pillow does not know, which OpenCV may still decode);
- :func:`png_truncated`: a PNG must end with its ``IEND`` chunk, so a file cut short
  (an interrupted copy) is found here instead of half-way through loading;
- :func:`odd_frames`: the frames whose aspect ratio is not the dataset's (the one at
  least 90% of its frames have), e.g. a 640x480 camera frame among 1024x512 panoramas,
  which resizing to the working size would squash without a word.

A truncated JPEG has no such cheap tell (libjpeg decodes it with a grey tail), so only
``check: full`` would find the few that fail to decode.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path

__all__ = ["ASPECT_TOLERANCE", "DATASET_SHARE", "frame_size", "odd_frames", "png_truncated"]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # IEND: length 0, type, CRC
#: Relative difference of width / height above which two frames have other shapes.
ASPECT_TOLERANCE = 0.02


def frame_size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` read from the file's header, or None when Pillow cannot say."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:  # lazy: the header only, no pixel decoded
            width, height = image.size
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        return None
    return (int(width), int(height)) if width > 0 and height > 0 else None


def png_truncated(path: Path) -> bool:
    """Whether ``path`` is a PNG that does not end with its IEND chunk."""
    try:
        with open(path, "rb") as handle:
            if handle.read(len(_PNG_SIGNATURE)) != _PNG_SIGNATURE:
                return False
            handle.seek(0, 2)
            if handle.tell() < len(_PNG_SIGNATURE) + len(_PNG_END):
                return True
            handle.seek(-len(_PNG_END), 2)
            return handle.read() != _PNG_END
    except OSError:
        return False  # the decoder will say what is wrong


def _shape(size: tuple[int, int]) -> str:
    ratio = Fraction(size[0], size[1]).limit_denominator(64)
    return f"{ratio.numerator}:{ratio.denominator}"


#: Share of the frames one shape must have to be the dataset's: below it, the frames
#: are of several shapes by design (a folder of two cameras' panoramas), not one odd frame.
DATASET_SHARE = 0.9


def odd_frames(sizes: Sequence[tuple[int, int] | None]) -> tuple[dict[int, str], str]:
    """``({index: why}, the dataset's shape)`` for the frames whose aspect ratio is not
    the one at least :data:`DATASET_SHARE` of the frames have (unknown sizes are left
    alone)."""
    known = [s for s in sizes if s is not None]
    if not known:
        return {}, ""
    common, _ = Counter(known).most_common(1)[0]
    ratio = common[0] / common[1]
    count = sum(abs(w / h - ratio) <= ASPECT_TOLERANCE * ratio for w, h in known)
    if count < DATASET_SHARE * len(known):
        return {}, ""
    shape = f"{_shape(common)}, e.g. {common[0]}x{common[1]}, like {count} of {len(known)}"
    odd = {}
    for i, size in enumerate(sizes):
        if size is not None and abs(size[0] / size[1] - ratio) > ASPECT_TOLERANCE * ratio:
            odd[i] = (
                f"its frame is {size[0]}x{size[1]} ({_shape(size)}), not the dataset's aspect "
                f"ratio ({shape}): resizing it to the working size would distort it"
            )
    return odd, shape
