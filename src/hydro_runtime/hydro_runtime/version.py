"""The version of the hydro packages: one for all of them (package.xml, CHANGELOG.md),
as the installed distribution says it; in every bag's metadata and every summary."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["HYDRO_VERSION", "VERSION_KEY"]

#: the key under which bags (custom_data) and summaries carry the version
VERSION_KEY = "hydro_version"

try:
    HYDRO_VERSION: str = version("hydro_runtime")
except PackageNotFoundError:  # sources on PYTHONPATH, not installed
    HYDRO_VERSION = "unknown"
