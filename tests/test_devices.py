"""Device listing: QUERYCAP parsing, stable names on a fake /dev tree, the "none found" text."""

from __future__ import annotations

import errno
import os
import struct
from pathlib import Path
from types import SimpleNamespace

import pytest

from stripescan.drivers.devices import (
    VIDIOC_QUERYCAP,
    Capability,
    describe_devices,
    list_cameras,
    list_serial_ports,
    parse_capability,
    query_capability,
)

CAPTURE, META_CAPTURE, STREAMING, DEVICE_CAPS = 0x1, 0x00800000, 0x04000000, 0x80000000


def capability_bytes(
    driver: bytes, card: bytes, bus: bytes, capabilities: int, device_caps: int
) -> bytes:
    """A struct v4l2_capability laid out by hand: 16 + 32 + 32 bytes of text, five u32s..."""
    text = driver.ljust(16, b"\0") + card.ljust(32, b"\0") + bus.ljust(32, b"\0")
    numbers = struct.pack("=III", 0x00060800, capabilities, device_caps)
    return text + numbers + bytes(12)  # ... the last three reserved


def test_the_ioctl_number_is_linuxs():
    assert VIDIOC_QUERYCAP == 0x80685600  # _IOR('V', 0, struct v4l2_capability), 104 bytes


def test_parse_capability_reads_hand_built_bytes():
    data = capability_bytes(
        b"uvcvideo", b"HD USB Camera: HD USB Camera", b"usb-0000:00:14.0-2", 0x84A00001, 0x04200001
    )
    assert len(data) == 104
    cap = parse_capability(data)
    assert (cap.driver, cap.card, cap.bus_info) == (
        "uvcvideo",
        "HD USB Camera: HD USB Camera",
        "usb-0000:00:14.0-2",
    )
    assert (cap.version, cap.capabilities, cap.device_caps) == (0x00060800, 0x84A00001, 0x04200001)
    assert cap.can_capture


def test_device_caps_decide_when_the_driver_fills_them_in():
    # The device can capture, but this node is its metadata node.
    metadata = parse_capability(
        capability_bytes(
            b"uvcvideo", b"Cam", b"usb-1", DEVICE_CAPS | CAPTURE | META_CAPTURE, META_CAPTURE
        )
    )
    assert not metadata.can_capture
    # An old driver without device_caps: the whole-device capabilities are the node's.
    old = parse_capability(capability_bytes(b"bttv", b"Card", b"PCI:1", CAPTURE, 0))
    assert old.can_capture
    mplane = parse_capability(capability_bytes(b"isp", b"ISP", b"platform", DEVICE_CAPS, 0x1000))
    assert mplane.can_capture


def test_parse_capability_refuses_the_wrong_size():
    with pytest.raises(ValueError, match="104 bytes, got 100"):
        parse_capability(bytes(100))


def fake_tree(root: Path) -> Path:
    """A /dev with two cameras (video0 capture + video1 metadata, video2 locked away)."""
    dev = root / "dev"
    for node in ("video0", "video1", "video2", "video10", "ttyACM0"):
        (dev / node).parent.mkdir(parents=True, exist_ok=True)
        (dev / node).touch()
    links = {
        "v4l/by-id/usb-Vendor_Cam_A1-video-index0": "../../video0",
        "v4l/by-id/usb-Vendor_Cam_A1-video-index1": "../../video1",
        "v4l/by-path/pci-0000:00:14.0-usb-0:2:1.0-video-index0": "../../video0",
        "v4l/by-path/pci-0000:00:14.0-usb-0:3:1.0-video-index0": "../../video2",
        "serial/by-id/usb-Arduino_Uno_75830-if00": "../../ttyACM0",
    }
    for name, target in links.items():
        (dev / name).parent.mkdir(parents=True, exist_ok=True)
        (dev / name).symlink_to(target)
    sysfs = root / "sys" / "class" / "video4linux" / "video2"
    sysfs.mkdir(parents=True)
    (sysfs / "name").write_text("Locked Cam\n")
    return dev


def fake_query(path: str) -> Capability:
    name = os.path.basename(path)
    if name == "video2":
        raise PermissionError(errno.EACCES, "Permission denied", path)
    caps = {"video0": CAPTURE | STREAMING, "video1": META_CAPTURE, "video10": CAPTURE}[name]
    return Capability("uvcvideo", f"Cam {name}", f"usb-{name}", 0, caps | DEVICE_CAPS, caps)


def test_cameras_get_their_stable_names_and_non_capture_nodes_are_left_out(tmp_path):
    dev = fake_tree(tmp_path)
    cameras = list_cameras(str(dev), str(tmp_path / "sys"), query=fake_query)
    assert [c.path for c in cameras] == [str(dev / n) for n in ("video0", "video2", "video10")]
    video0, video2, video10 = cameras
    assert video0.stable_names == (
        str(dev / "v4l/by-id/usb-Vendor_Cam_A1-video-index0"),
        str(dev / "v4l/by-path/pci-0000:00:14.0-usb-0:2:1.0-video-index0"),
    )
    assert (video0.card, video0.driver, video0.bus_info, video0.error) == (
        "Cam video0",
        "uvcvideo",
        "usb-video0",
        None,
    )
    # Listed, with the reason and the sysfs name, rather than dropped.
    assert video2.error == "permission denied (is the user in the 'video' group?)"
    assert video2.card == "Locked Cam"
    assert video2.stable_names == (
        str(dev / "v4l/by-path/pci-0000:00:14.0-usb-0:3:1.0-video-index0"),
    )
    assert video10.stable_names == ()


def test_a_node_that_is_no_v4l2_device_says_so(tmp_path):
    (tmp_path / "video0").touch()
    [camera] = list_cameras(str(tmp_path), str(tmp_path / "sys"))  # the real ioctl, on a file
    assert camera.error == "not a V4L2 device (VIDIOC_QUERYCAP not supported)"


def test_serial_ports_get_their_by_id_names(tmp_path):
    dev = fake_tree(tmp_path)
    ports = [
        SimpleNamespace(
            device=str(dev / "ttyACM0"), description="Arduino Uno", hwid="USB VID:PID=2341:0043"
        ),
        SimpleNamespace(device=str(dev / "ttyS0"), description="n/a", hwid="PNP0501"),
    ]
    listed = list_serial_ports(str(dev), comports=lambda: reversed(ports))
    assert [p.device for p in listed] == [str(dev / "ttyACM0"), str(dev / "ttyS0")]
    assert listed[0].stable_names == (str(dev / "serial/by-id/usb-Arduino_Uno_75830-if00"),)
    assert listed[1].stable_names == ()
    assert (listed[0].description, listed[0].hwid) == ("Arduino Uno", "USB VID:PID=2341:0043")


def test_describe_devices_says_plainly_when_there_are_none(tmp_path):
    (tmp_path / "dev").mkdir()
    text = describe_devices(str(tmp_path / "dev"), str(tmp_path / "sys"), comports=list)
    assert f"no V4L2 capture devices found (looked in {tmp_path / 'dev'}/video*)" in text
    assert "no serial ports found" in text


def test_describe_devices_lists_devices_with_their_stable_names(tmp_path):
    dev = fake_tree(tmp_path)
    port = SimpleNamespace(
        device=str(dev / "ttyACM0"), description="Arduino Uno", hwid="USB 2341:0043"
    )
    text = describe_devices(
        str(dev), str(tmp_path / "sys"), query=fake_query, comports=lambda: [port]
    )
    lines = text.splitlines()
    assert f"  {dev / 'video0'}  Cam video0  (uvcvideo, usb-video0)" in lines
    assert f"    {dev / 'v4l/by-id/usb-Vendor_Cam_A1-video-index0'}" in lines
    assert any("video2  Locked Cam  cannot be queried: permission denied" in line for line in lines)
    assert f"  {dev / 'ttyACM0'}  Arduino Uno  (USB 2341:0043)" in lines
    assert f"    {dev / 'serial/by-id/usb-Arduino_Uno_75830-if00'}" in lines
    assert "found" not in text


def test_by_default_the_real_dev_is_looked_in():
    text = describe_devices(comports=list)
    assert text.startswith("Cameras (V4L2 capture devices):\n")
    if not any(Path("/dev").glob("video*")):
        assert "no V4L2 capture devices found (looked in /dev/video*)" in text


@pytest.mark.hardware
def test_a_real_camera_is_listed_as_a_capture_device():
    device = os.environ.get("STRIPESCAN_TEST_CAMERA", "/dev/video0")
    capability = query_capability(device)
    assert capability.can_capture
    cameras = list_cameras()
    assert os.path.realpath(device) in [c.path for c in cameras]
    camera = next(c for c in cameras if c.path == os.path.realpath(device))
    assert camera.error is None and camera.card
