"""The V4L2 ioctls OpenCV does not offer: what a device can capture, and its controls.

``VIDIOC_ENUM_FMT`` (pixel formats), ``VIDIOC_ENUM_FRAMESIZES`` and
``VIDIOC_ENUM_FRAMEINTERVALS`` (sizes and frame rates), ``VIDIOC_QUERYCTRL`` (the controls,
walked with ``V4L2_CTRL_FLAG_NEXT_CTRL``), and ``VIDIOC_G_CTRL`` / ``VIDIOC_S_CTRL`` (a
control's value, e.g. ``V4L2_CID_AUTOGAIN``, which OpenCV's V4L2 backend has no property for).
The structs are those of ``linux/videodev2.h``, packed in native byte order; each parser takes
the bytes the kernel filled in, so they are tested without a camera. ``ioctl`` is
``fcntl.ioctl`` on a descriptor opened read-write and non-blocking (controls may be set while
another descriptor streams).
"""

from __future__ import annotations

import errno
import fcntl
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from fractions import Fraction

_IOC_WRITE, _IOC_READ = 1, 2

CAPABILITY = struct.Struct("=16s32s32sIII12x")  # v4l2_capability
FMTDESC = struct.Struct("=III32sII12x")  # v4l2_fmtdesc
FRMSIZE = struct.Struct("=III6I8x")  # v4l2_frmsizeenum (the union as 6 u32)
FRMIVAL = struct.Struct("=IIIII6I8x")  # v4l2_frmivalenum (the union as 6 u32)
QUERYCTRL = struct.Struct("=II32siiiiI8x")  # v4l2_queryctrl
CONTROL = struct.Struct("=Ii")  # v4l2_control

BUF_TYPE_VIDEO_CAPTURE = 1
FRMSIZE_DISCRETE, FRMSIZE_CONTINUOUS, FRMSIZE_STEPWISE = 1, 2, 3
FRMIVAL_DISCRETE = 1
CTRL_FLAG_DISABLED = 0x0001
CTRL_FLAG_NEXT_CTRL = 0x80000000
CTRL_TYPES = {1: "int", 2: "bool", 3: "menu", 4: "button", 5: "int64", 6: "class", 7: "string",
              8: "bitmask", 9: "int menu"}  # fmt: skip
CID_AUTOGAIN = 0x00980912  # V4L2_CID_BASE + 18
CID_GAIN = 0x00980913


def _iowr(number: int, size: int) -> int:
    """Linux's _IOWR('V', number, size)."""
    return ((_IOC_READ | _IOC_WRITE) << 30) | (size << 16) | (ord("V") << 8) | number


def _ior(number: int, size: int) -> int:
    """Linux's _IOR('V', number, size)."""
    return (_IOC_READ << 30) | (size << 16) | (ord("V") << 8) | number


VIDIOC_QUERYCAP = _ior(0, CAPABILITY.size)
VIDIOC_ENUM_FMT = _iowr(2, FMTDESC.size)
VIDIOC_G_CTRL = _iowr(27, CONTROL.size)
VIDIOC_S_CTRL = _iowr(28, CONTROL.size)
VIDIOC_QUERYCTRL = _iowr(36, QUERYCTRL.size)
VIDIOC_ENUM_FRAMESIZES = _iowr(74, FRMSIZE.size)
VIDIOC_ENUM_FRAMEINTERVALS = _iowr(75, FRMIVAL.size)

Ioctl = Callable[[int, bytearray], None]
"""An ioctl on one open device: (request, buffer filled in place); OSError as the kernel's."""


@dataclass(frozen=True)
class PixelFormat:
    """A pixel format the device captures: its FourCC and the driver's description."""

    fourcc: str
    description: str


@dataclass(frozen=True)
class FrameSize:
    """A frame size (px) and its frame rates (fps), fastest first; a stepwise or continuous
    range is given as its smallest and largest sizes with ``stepwise`` set."""

    width: int
    height: int
    rates_fps: tuple[float, ...] = ()
    stepwise: bool = False


@dataclass(frozen=True)
class Control:
    """A control: V4L2 id, name, kind (``int``, ``bool``, ``menu`` …), range and default."""

    id: int
    name: str
    kind: str
    minimum: int
    maximum: int
    step: int
    default: int


def fourcc_code(text: str) -> int:
    """The V4L2/OpenCV integer of a four-character code such as ``"GREY"``."""
    return int.from_bytes(text.encode("ascii"), "little")


def fourcc_text(code: float) -> str:
    """The four characters of a FourCC integer (as OpenCV's ``get()`` returns it, a float)."""
    value = int(code)
    if not 0 <= value < 2**32:
        return repr(code)
    return value.to_bytes(4, "little").decode("ascii", "replace")


def _c_string(field: bytes) -> str:
    return field.split(b"\0", 1)[0].decode("utf-8", "replace")


def open_ioctl(path: str) -> tuple[Ioctl, Callable[[], None]]:
    """An ioctl on the device at ``path`` and the function that closes it."""
    fd = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    return (lambda request, buffer: fcntl.ioctl(fd, request, buffer)), (lambda: os.close(fd))


def _enumerate(ioctl: Ioctl, request: int, packed: Callable[[int], bytes]) -> Iterator[bytes]:
    """The buffers the kernel fills in for index 0, 1, … until it says EINVAL (no more)."""
    index = 0
    while True:
        buffer = bytearray(packed(index))
        try:
            ioctl(request, buffer)
        except OSError as error:
            if error.errno == errno.EINVAL:
                return
            raise
        yield bytes(buffer)
        index += 1


def pixel_formats(ioctl: Ioctl) -> list[PixelFormat]:
    """The capture formats (VIDIOC_ENUM_FMT)."""
    formats = []
    for data in _enumerate(
        ioctl, VIDIOC_ENUM_FMT, lambda i: FMTDESC.pack(i, BUF_TYPE_VIDEO_CAPTURE, 0, b"", 0, 0)
    ):
        _, _, _, description, pixelformat, _ = FMTDESC.unpack(data)
        formats.append(PixelFormat(fourcc_text(pixelformat), _c_string(description)))
    return formats


def frame_sizes(ioctl: Ioctl, fourcc: str) -> list[FrameSize]:
    """The sizes of format ``fourcc`` with their frame rates (VIDIOC_ENUM_FRAMESIZES and
    VIDIOC_ENUM_FRAMEINTERVALS)."""
    code = fourcc_code(fourcc)
    sizes = []
    for data in _enumerate(
        ioctl, VIDIOC_ENUM_FRAMESIZES, lambda i: FRMSIZE.pack(i, code, 0, *([0] * 6))
    ):
        _, _, kind, *union = FRMSIZE.unpack(data)
        if kind == FRMSIZE_DISCRETE:
            width, height = union[0], union[1]
            sizes.append(FrameSize(width, height, _rates(ioctl, code, width, height)))
        else:  # stepwise or continuous: min_w, max_w, step_w, min_h, max_h, step_h
            sizes.append(FrameSize(union[0], union[3], stepwise=True))
            sizes.append(FrameSize(union[1], union[4], stepwise=True))
            break  # a range is the only entry
    return sizes


def _rates(ioctl: Ioctl, code: int, width: int, height: int) -> tuple[float, ...]:
    rates = []
    for data in _enumerate(
        ioctl,
        VIDIOC_ENUM_FRAMEINTERVALS,
        lambda i: FRMIVAL.pack(i, code, width, height, 0, *([0] * 6)),
    ):
        _, _, _, _, kind, numerator, denominator, *_ = FRMIVAL.unpack(data)
        if kind == FRMIVAL_DISCRETE and numerator:
            rates.append(float(Fraction(denominator, numerator)))
        else:
            break  # a continuous or stepwise range: its rates are not listed one by one
    return tuple(sorted(rates, reverse=True))


def controls(ioctl: Ioctl) -> list[Control]:
    """The enabled controls (VIDIOC_QUERYCTRL with V4L2_CTRL_FLAG_NEXT_CTRL), class headings
    left out."""
    found = []
    next_id = CTRL_FLAG_NEXT_CTRL
    while True:
        buffer = bytearray(QUERYCTRL.pack(next_id, 0, b"", 0, 0, 0, 0, 0))
        try:
            ioctl(VIDIOC_QUERYCTRL, buffer)
        except OSError as error:
            if error.errno == errno.EINVAL:
                return found
            raise
        cid, kind, name, minimum, maximum, step, default, flags = QUERYCTRL.unpack(bytes(buffer))
        next_id = cid | CTRL_FLAG_NEXT_CTRL
        kind_name = CTRL_TYPES.get(kind, f"type {kind}")
        if flags & CTRL_FLAG_DISABLED or kind_name == "class":
            continue
        found.append(Control(cid, _c_string(name), kind_name, minimum, maximum, step, default))


def get_control(ioctl: Ioctl, cid: int) -> int:
    """A control's value (VIDIOC_G_CTRL)."""
    buffer = bytearray(CONTROL.pack(cid, 0))
    ioctl(VIDIOC_G_CTRL, buffer)
    return CONTROL.unpack(bytes(buffer))[1]


def set_control(ioctl: Ioctl, cid: int, value: int) -> None:
    """Set a control (VIDIOC_S_CTRL)."""
    ioctl(VIDIOC_S_CTRL, bytearray(CONTROL.pack(cid, int(value))))
