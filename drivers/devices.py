"""List the V4L2 capture devices and serial ports of this machine, for ``stripescan devices``.

Cameras are found as ``/dev/video*`` nodes and asked what they are with the VIDIOC_QUERYCAP
ioctl; nodes that cannot capture video (a UVC camera's metadata node, encoders) are left out,
and a node that cannot be asked (no permission) is listed with the reason. Each device also
gets the stable names udev gives it (``/dev/v4l/by-id``, ``/dev/v4l/by-path``,
``/dev/serial/by-id``, ``/dev/serial/by-path``), which, unlike ``/dev/videoN`` or
``/dev/ttyACMN``, do not change with the order devices were plugged in.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from serial.tools import list_ports

from stripescan.drivers.cameras.v4l2_ioctl import (
    CAPABILITY,
    VIDIOC_QUERYCAP,
    Control,
    FrameSize,
    PixelFormat,
    controls,
    frame_sizes,
    open_ioctl,
    pixel_formats,
)
from stripescan.drivers.session.session_format import PIXEL_FORMATS

V4L2_CAP_VIDEO_CAPTURE = 0x00000001
V4L2_CAP_VIDEO_CAPTURE_MPLANE = 0x00001000
V4L2_CAP_DEVICE_CAPS = 0x80000000

_VIDEO_NODE = re.compile(r"video([0-9]+)")


@dataclass(frozen=True)
class Capability:
    """The answer to VIDIOC_QUERYCAP; ``device_caps`` is what this node (not the whole device)
    can do."""

    driver: str
    card: str
    bus_info: str
    version: int
    capabilities: int
    device_caps: int

    @property
    def node_caps(self) -> int:
        """The capabilities of this node: device_caps when the driver fills it in."""
        if self.capabilities & V4L2_CAP_DEVICE_CAPS:
            return self.device_caps
        return self.capabilities

    @property
    def can_capture(self) -> bool:
        """True when the node captures video (single- or multi-planar)."""
        return bool(self.node_caps & (V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_VIDEO_CAPTURE_MPLANE))


@dataclass(frozen=True)
class CameraModes:
    """What a capture node offers: its pixel formats, each with its frame sizes and rates,
    and its controls."""

    formats: tuple[tuple[PixelFormat, tuple[FrameSize, ...]], ...]
    controls: tuple[Control, ...]


@dataclass(frozen=True)
class CameraDevice:
    """A V4L2 capture node. ``error`` says why it could not be queried (then the other fields
    are what sysfs tells, or empty); ``modes`` what it offers, None when that could not be read
    (``modes_error`` says why)."""

    path: str
    card: str
    driver: str
    bus_info: str
    stable_names: tuple[str, ...]
    error: str | None = None
    modes: CameraModes | None = None
    modes_error: str | None = None


def query_modes(path: str) -> CameraModes:
    """The formats, sizes, frame rates and controls of the node at ``path``; OSError when it
    cannot be opened or asked."""
    ioctl, close = open_ioctl(path)
    try:
        formats = tuple(
            (fmt, tuple(frame_sizes(ioctl, fmt.fourcc))) for fmt in pixel_formats(ioctl)
        )
        return CameraModes(formats, tuple(controls(ioctl)))
    finally:
        close()


@dataclass(frozen=True)
class SerialPort:
    """A serial port as pyserial lists it, with its stable udev names."""

    device: str
    description: str
    hwid: str
    stable_names: tuple[str, ...]


def parse_capability(data: bytes) -> Capability:
    """Decode the bytes of a struct v4l2_capability (104 bytes, native byte order)."""
    if len(data) != CAPABILITY.size:
        raise ValueError(f"struct v4l2_capability is {CAPABILITY.size} bytes, got {len(data)}")
    driver, card, bus_info, version, capabilities, device_caps = CAPABILITY.unpack(data)
    return Capability(
        _c_string(driver), _c_string(card), _c_string(bus_info), version, capabilities, device_caps
    )


def query_capability(path: str) -> Capability:
    """Ask the node at ``path`` VIDIOC_QUERYCAP; OSError when it cannot be opened or asked."""
    # Read-only and non-blocking: enough for the query, needs no write permission and does not
    # wait on a device another program is streaming from.
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        buffer = bytearray(CAPABILITY.size)
        fcntl.ioctl(fd, VIDIOC_QUERYCAP, buffer)
    finally:
        os.close(fd)
    return parse_capability(bytes(buffer))


def list_cameras(
    dev_dir: str = "/dev",
    sys_dir: str = "/sys",
    *,
    query: Callable[[str], Capability] = query_capability,
    modes: Callable[[str], CameraModes] = query_modes,
) -> list[CameraDevice]:
    """The video capture nodes under ``dev_dir`` in node-number order, with what each offers
    (``modes``).

    A node that cannot be queried is listed with ``error`` and the name sysfs gives it under
    ``sys_dir``; a node that answers but cannot capture video is left out.
    """
    devices = []
    for node in _video_nodes(dev_dir):
        stable = stable_names(
            node, [Path(dev_dir, "v4l", "by-id"), Path(dev_dir, "v4l", "by-path")]
        )
        try:
            capability = query(node)
        except OSError as error:
            card = _sysfs_name(sys_dir, Path(node).name)
            devices.append(CameraDevice(node, card, "", "", stable, _reason(error)))
            continue
        if not capability.can_capture:
            continue
        try:
            offered, why = modes(node), None
        except OSError as error:
            offered, why = None, _reason(error)
        devices.append(
            CameraDevice(
                node, capability.card, capability.driver, capability.bus_info, stable,
                modes=offered, modes_error=why,
            )
        )  # fmt: skip
    return devices


def list_serial_ports(
    dev_dir: str = "/dev", *, comports: Callable[[], Iterable[Any]] = list_ports.comports
) -> list[SerialPort]:
    """The serial ports pyserial finds, sorted by device, with their /dev/serial names."""
    folders = [Path(dev_dir, "serial", "by-id"), Path(dev_dir, "serial", "by-path")]
    ports = [
        SerialPort(port.device, port.description, port.hwid, stable_names(port.device, folders))
        for port in comports()
    ]
    return sorted(ports, key=lambda port: port.device)


def stable_names(node: str, folders: Iterable[Path]) -> tuple[str, ...]:
    """The symlinks in ``folders`` (in that order, each sorted) that resolve to ``node``."""
    target = os.path.realpath(node)
    names = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for link in sorted(folder.iterdir()):
            if link.is_symlink() and os.path.realpath(link) == target:
                names.append(str(link))
    return tuple(names)


def describe_devices(
    dev_dir: str = "/dev",
    sys_dir: str = "/sys",
    *,
    query: Callable[[str], Capability] = query_capability,
    modes: Callable[[str], CameraModes] = query_modes,
    comports: Callable[[], Iterable[Any]] = list_ports.comports,
) -> str:
    """The text ``stripescan devices`` prints: cameras with their stable names, formats, sizes,
    frame rates and controls, then serial ports."""
    lines = ["Cameras (V4L2 capture devices):"]
    cameras = list_cameras(dev_dir, sys_dir, query=query, modes=modes)
    if not cameras:
        lines.append(
            f"  no V4L2 capture devices found (looked in {os.path.join(dev_dir, 'video*')})"
        )
    for camera in cameras:
        if camera.error is None:
            lines.append(f"  {camera.path}  {camera.card}  ({camera.driver}, {camera.bus_info})")
        else:
            name = f"  {camera.card}" if camera.card else ""
            lines.append(f"  {camera.path}{name}  cannot be queried: {camera.error}")
        lines += [f"    {name}" for name in camera.stable_names]
        lines += _modes_lines(camera)
    lines.append("Serial ports:")
    ports = list_serial_ports(dev_dir, comports=comports)
    if not ports:
        lines.append("  no serial ports found")
    for port in ports:
        lines.append(f"  {port.device}  {port.description}  ({port.hwid})")
        lines += [f"    {name}" for name in port.stable_names]
    return "\n".join(lines) + "\n"


def _modes_lines(camera: CameraDevice) -> list[str]:
    """A camera's formats (lossy ones marked: the rig refuses them), sizes with frame rates,
    and controls with their ranges, indented under it."""
    if camera.modes_error is not None:
        return [f"    formats and controls cannot be read: {camera.modes_error}"]
    if camera.modes is None:
        return []
    lines = []
    for fmt, sizes in camera.modes.formats:
        lossless = "" if fmt.fourcc in PIXEL_FORMATS else ", lossy: not for stripes"
        lines.append(f"    format {fmt.fourcc} ({fmt.description}{lossless})")
        for size in sizes:
            rates = ", ".join(f"{rate:g}" for rate in size.rates_fps)
            kind = " (range end)" if size.stepwise else ""
            lines.append(
                f"      {size.width}x{size.height}{kind}" + (f"  {rates} fps" if rates else "")
            )
    for control in camera.modes.controls:
        lines.append(
            f"    control {control.name} ({control.kind}) {control.minimum}..{control.maximum}"
            f" step {control.step}, default {control.default}"
        )
    return lines


def _video_nodes(dev_dir: str) -> list[str]:
    folder = Path(dev_dir)
    if not folder.is_dir():
        return []
    numbered = []
    for entry in folder.iterdir():
        match = _VIDEO_NODE.fullmatch(entry.name)
        if match:
            numbered.append((int(match.group(1)), str(entry)))
    return [path for _, path in sorted(numbered)]


def _sysfs_name(sys_dir: str, node_name: str) -> str:
    try:
        return Path(sys_dir, "class", "video4linux", node_name, "name").read_text().strip()
    except OSError:
        return ""


def _reason(error: OSError) -> str:
    if error.errno in (errno.EACCES, errno.EPERM):
        return "permission denied (is the user in the 'video' group?)"
    if error.errno == errno.ENOTTY:
        return "not a V4L2 device (VIDIOC_QUERYCAP not supported)"
    return error.strerror or str(error)


def _c_string(field: bytes) -> str:
    return field.split(b"\0", 1)[0].decode("utf-8", "replace")
