"""uav-twin: MAVLink digital twin and mission executor for solar-powered UAV networks."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("uav-twin")
except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
    __version__ = "0.0.0+local"
