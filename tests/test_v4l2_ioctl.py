"""The V4L2 ioctls for formats, sizes, frame rates and controls, against a stand-in kernel that
fills in the structs of linux/videodev2.h as a UVC camera's driver does; and what
``stripescan devices`` makes of them."""

from __future__ import annotations

import errno
import struct

import pytest

from stripescan.drivers.cameras import v4l2_ioctl as v4l2
from stripescan.drivers.devices import CameraModes, describe_devices

GAIN, AUTOGAIN, BRIGHTNESS, CLASS, DISABLED = (
    0x00980913,
    0x00980912,
    0x00980900,
    0x00980001,
    0x0098091F,
)


class FakeKernel:
    """A camera with YUYV (640x480 at 30 and 15 fps, 320x240 at 30) and MJPG (a stepwise
    range), and five controls: a class heading, brightness, auto gain, gain, a disabled one."""

    formats = [("YUYV", b"YUYV 4:2:2"), ("MJPG", b"Motion-JPEG")]
    sizes = {"YUYV": [((640, 480), [(1, 30), (1, 15)]), ((320, 240), [(1, 30)])]}
    controls = [  # id, type, name, min, max, step, default, flags
        (CLASS, 6, b"User Controls", 0, 0, 0, 0, 0),
        (BRIGHTNESS, 1, b"Brightness", -64, 64, 1, 0, 0),
        (AUTOGAIN, 2, b"Gain, Automatic", 0, 1, 1, 1, 0),
        (GAIN, 1, b"Gain", 0, 100, 1, 32, 0),
        (DISABLED, 1, b"Old Thing", 0, 1, 1, 0, v4l2.CTRL_FLAG_DISABLED),
    ]

    def __init__(self) -> None:
        self.values = {cid: default for cid, _, _, _, _, _, default, _ in self.controls}

    def __call__(self, request: int, buffer: bytearray) -> None:
        if request == v4l2.VIDIOC_ENUM_FMT:
            index, kind, *_ = v4l2.FMTDESC.unpack(buffer)
            if kind != v4l2.BUF_TYPE_VIDEO_CAPTURE or index >= len(self.formats):
                raise OSError(errno.EINVAL, "Invalid argument")
            fourcc, text = self.formats[index]
            buffer[:] = v4l2.FMTDESC.pack(index, kind, 0, text, v4l2.fourcc_code(fourcc), 0)
        elif request == v4l2.VIDIOC_ENUM_FRAMESIZES:
            index, code, *_ = v4l2.FRMSIZE.unpack(buffer)
            fourcc = v4l2.fourcc_text(code)
            if fourcc == "MJPG" and index == 0:
                buffer[:] = v4l2.FRMSIZE.pack(
                    0, code, v4l2.FRMSIZE_STEPWISE, 160, 1920, 16, 120, 1080, 8
                )
                return
            if fourcc not in self.sizes or index >= len(self.sizes[fourcc]):
                raise OSError(errno.EINVAL, "Invalid argument")
            (width, height), _ = self.sizes[fourcc][index]
            buffer[:] = v4l2.FRMSIZE.pack(
                index, code, v4l2.FRMSIZE_DISCRETE, width, height, 0, 0, 0, 0
            )
        elif request == v4l2.VIDIOC_ENUM_FRAMEINTERVALS:
            index, code, width, height, *_ = v4l2.FRMIVAL.unpack(buffer)
            rates = dict(self.sizes[v4l2.fourcc_text(code)])[(width, height)]
            if index >= len(rates):
                raise OSError(errno.EINVAL, "Invalid argument")
            buffer[:] = v4l2.FRMIVAL.pack(
                index, code, width, height, v4l2.FRMIVAL_DISCRETE, *rates[index], 0, 0, 0, 0
            )
        elif request == v4l2.VIDIOC_QUERYCTRL:
            (asked,) = struct.unpack_from("=I", buffer)
            after = asked & ~v4l2.CTRL_FLAG_NEXT_CTRL
            later = [c for c in self.controls if c[0] > after]
            if not later:
                raise OSError(errno.EINVAL, "Invalid argument")
            buffer[:] = v4l2.QUERYCTRL.pack(*later[0])
        elif request in (v4l2.VIDIOC_G_CTRL, v4l2.VIDIOC_S_CTRL):
            cid, value = v4l2.CONTROL.unpack(buffer)
            if cid not in self.values:
                raise OSError(errno.EINVAL, "Invalid argument")
            if request == v4l2.VIDIOC_S_CTRL:
                self.values[cid] = value
            buffer[:] = v4l2.CONTROL.pack(cid, self.values[cid])
        else:
            raise OSError(errno.ENOTTY, "Inappropriate ioctl for device")


def test_the_ioctl_numbers_are_linuxs():
    # From linux/videodev2.h on x86_64: _IOWR('V', n, struct) with the structs' sizes.
    assert v4l2.VIDIOC_ENUM_FMT == 0xC0405602
    assert v4l2.VIDIOC_ENUM_FRAMESIZES == 0xC02C564A
    assert v4l2.VIDIOC_ENUM_FRAMEINTERVALS == 0xC034564B
    assert v4l2.VIDIOC_QUERYCTRL == 0xC0445624
    assert (v4l2.VIDIOC_G_CTRL, v4l2.VIDIOC_S_CTRL) == (0xC008561B, 0xC008561C)


def test_formats_sizes_and_frame_rates_are_enumerated():
    kernel = FakeKernel()
    assert v4l2.pixel_formats(kernel) == [
        v4l2.PixelFormat("YUYV", "YUYV 4:2:2"),
        v4l2.PixelFormat("MJPG", "Motion-JPEG"),
    ]
    assert v4l2.frame_sizes(kernel, "YUYV") == [
        v4l2.FrameSize(640, 480, (30.0, 15.0)),
        v4l2.FrameSize(320, 240, (30.0,)),
    ]
    assert v4l2.frame_sizes(kernel, "MJPG") == [
        v4l2.FrameSize(160, 120, stepwise=True),
        v4l2.FrameSize(1920, 1080, stepwise=True),
    ]


def test_controls_are_walked_without_class_headings_or_disabled_ones_and_can_be_set():
    kernel = FakeKernel()
    names = [control.name for control in v4l2.controls(kernel)]
    assert names == ["Brightness", "Gain, Automatic", "Gain"]
    gain = v4l2.controls(kernel)[2]
    assert (gain.kind, gain.minimum, gain.maximum, gain.default) == ("int", 0, 100, 32)
    v4l2.set_control(kernel, AUTOGAIN, 0)
    assert v4l2.get_control(kernel, AUTOGAIN) == 0
    with pytest.raises(OSError) as error:
        v4l2.get_control(kernel, 0x1234)
    assert error.value.errno == errno.EINVAL


def test_devices_lists_each_cameras_formats_sizes_rates_and_controls(tmp_path):
    from tests.test_devices import fake_query, fake_tree

    dev = fake_tree(tmp_path)
    kernel = FakeKernel()

    def modes(path: str) -> CameraModes:
        formats = tuple(
            (fmt, tuple(v4l2.frame_sizes(kernel, fmt.fourcc))) for fmt in v4l2.pixel_formats(kernel)
        )
        return CameraModes(formats, tuple(v4l2.controls(kernel)))

    text = describe_devices(
        str(dev), str(tmp_path / "sys"), query=fake_query, modes=modes, comports=list
    )
    lines = text.splitlines()
    assert "    format YUYV (YUYV 4:2:2)" in lines
    assert "      640x480  30, 15 fps" in lines
    assert "    format MJPG (Motion-JPEG, lossy: not for stripes)" in lines
    assert "      1920x1080 (range end)" in lines
    assert "    control Gain (int) 0..100 step 1, default 32" in lines
    assert "    control Gain, Automatic (bool) 0..1 step 1, default 1" in lines
