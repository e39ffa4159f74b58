"""lopf: LiDAR-only person following (LoPF) for spinning 3D LiDARs."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("lopf")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
