"""stripescan: the application — configuration, workflows, the simulator and the command line."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("stripescan")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
