"""Large JPEGs are decoded at reduced scale, but never below the working size."""

import cv2
import numpy as np
import pytest

from vprbench.data.images import ImageReader


def smooth_jpeg(path, h, w):
    """A smooth colour image (so JPEG scaling and full decode agree closely)."""
    y, x = np.mgrid[0:h, 0:w]
    bgr = np.stack([x * 255 // w, y * 255 // h, (x + y) * 255 // (h + w)], -1).astype(np.uint8)
    assert cv2.imwrite(str(path), bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
    return bgr


@pytest.mark.parametrize(
    "file_size, size, flag",
    [
        ((512, 1024), (64, 128), cv2.IMREAD_REDUCED_COLOR_8),  # exactly 1/8
        ((512, 1024), (100, 200), cv2.IMREAD_REDUCED_COLOR_4),  # 1/8 would be too small
        ((514, 1030), (128, 257), cv2.IMREAD_REDUCED_COLOR_4),  # 1/4 (129x258) fits
        ((514, 1030), (130, 258), cv2.IMREAD_REDUCED_COLOR_2),  # 1/4 too small: 1/2
        ((300, 600), (200, 400), cv2.IMREAD_COLOR),  # not much larger: full decode
    ],
)
def test_reduced_decode_picks_the_largest_safe_factor(tmp_path, file_size, size, flag):
    path = tmp_path / "pano.jpg"
    smooth_jpeg(path, *file_size)
    image = ImageReader(size).read(path)
    decoded = cv2.imdecode(np.fromfile(path, np.uint8), flag)
    assert decoded.shape[0] >= size[0] and decoded.shape[1] >= size[1]  # never upsampled
    expected = cv2.resize(decoded[..., ::-1], size[::-1], interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(image, expected)
    # close to a full decode + INTER_AREA (what version 1 of the loader did)
    full = cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    full = cv2.resize(full, size[::-1], interpolation=cv2.INTER_AREA)
    assert np.abs(image.astype(int) - full).mean() < 2.0


def test_png_and_transformed_images_decode_in_full(tmp_path):
    path = tmp_path / "pano.png"
    bgr = smooth_jpeg(tmp_path / "unused.jpg", 256, 512)
    cv2.imwrite(str(path), bgr)
    image = ImageReader((32, 64)).read(path)
    np.testing.assert_array_equal(
        image, cv2.resize(bgr[..., ::-1], (64, 32), interpolation=cv2.INTER_AREA)
    )
    jpg = tmp_path / "unused.jpg"
    seen = []
    reader = ImageReader((32, 64), transform=lambda im: seen.append(im.shape) or im)
    reader.read(jpg)
    assert seen == [(256, 512, 3)]
