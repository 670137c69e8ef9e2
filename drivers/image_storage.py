"""How a recorded session stores its images on disk: PNG, or Netpbm (PGM for grey, PPM for
colour). Apart from the session format so that what offers the choice (a command line, a rig
file) loads neither OpenCV nor numpy.

PNG is small and slow to code: a noisy 640x480 stripe frame is 66 kB and takes 5.5 ms to
encode (Huffman-only deflate) and 1.8 ms to read and decode. Netpbm is the raw bytes under a
short header: 307 kB, 0.05 ms to encode and 0.08 ms to read and decode. ImageMagick, GIMP,
Pillow and OpenCV read both.
"""

from __future__ import annotations

IMAGE_FORMATS = ("png", "netpbm")

# Per format and colour: the file suffix, the bytes a file starts with, and the file in words.
_FILES = {
    ("png", False): (".png", b"\x89PNG\r\n\x1a\n", "a PNG file"),
    ("png", True): (".png", b"\x89PNG\r\n\x1a\n", "a PNG file"),
    ("netpbm", False): (".pgm", b"P5", "a binary PGM file (P5)"),
    ("netpbm", True): (".ppm", b"P6", "a binary PPM file (P6)"),
}


def image_suffix(images: str, colour: bool) -> str:
    """The file suffix of a grey or ``colour`` image stored as ``images`` (one of
    IMAGE_FORMATS): .png, or .pgm and .ppm for Netpbm."""
    return _FILES[images, colour][0]


def image_description(images: str, colour: bool) -> str:
    """A grey or ``colour`` image file stored as ``images``, in words."""
    return f"{_FILES[images, colour][2]} (images: {images})"


def is_image_file(data: bytes | memoryview, images: str, colour: bool) -> bool:
    """Whether the bytes ``data`` start as a grey or ``colour`` image file stored as
    ``images`` does."""
    magic = _FILES[images, colour][1]
    return bytes(data[: len(magic)]) == magic
