"""thmcosim: thermo-hydro-mechanical co-simulation of cracked porous materials (the framework, no physics)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("thmcosim")
except PackageNotFoundError:  # pragma: no cover - a source tree that is not installed
    __version__ = "0+unknown"
