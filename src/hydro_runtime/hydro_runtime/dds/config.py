"""Where the Cyclone DDS configuration comes from: ``CYCLONEDDS_URI``, else ours.

Every process of a graph, on hydro's DDS transport and on rclpy (rmw_cyclonedds_cpp), gets
the loopback-only configuration unless the user chose another: ``CYCLONEDDS_URI`` from
config/cyclonedds.xml and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (rmw_cyclonedds_cpp
then adds its own loopback fragment before the file's, which wins where both speak).

Every participant of hydro's own transport comes from :func:`participant`, which refuses to
create one where the environment asks for DDS Security (``ROS_SECURITY_ENABLE=true``): the
PyPI Cyclone DDS it runs on has no security plugins, so it would join unauthenticated and
unencrypted beside a secure graph.
"""

from __future__ import annotations

import ipaddress
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import unquote, urlparse

from ..config_paths import find_config

if TYPE_CHECKING:
    from cyclonedds.domain import DomainParticipant

__all__ = [
    "NO_SECURITY",
    "SecurityUnavailable",
    "apply_default_config",
    "default_config_path",
    "domain_id",
    "loopback_env",
    "network_exposure",
    "participant",
    "security_requested",
]

#: why hydro's DDS transport does not run where DDS Security is asked for
NO_SECURITY = (
    "ROS_SECURITY_ENABLE=true, but hydro's DDS transport runs on the PyPI Cyclone DDS, "
    "which has no DDS Security plugins: it would join the graph unauthenticated. Run this "
    "node on rclpy (HYDRO_TRANSPORT=rclpy; hydro launch --secure does), or call the "
    "services from ros2cli with an enclave (docs/safety.md)"
)


class SecurityUnavailable(RuntimeError):
    """hydro's DDS transport was asked to join a graph that wants DDS Security."""


def security_requested(environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``environ`` (default: this process's) asks for DDS Security, as rcl reads
    ``ROS_SECURITY_ENABLE`` (exactly ``true``: rcl takes ``True`` or ``1`` as off)."""
    env = os.environ if environ is None else environ
    return env.get("ROS_SECURITY_ENABLE", "") == "true"


def participant(domain: int) -> DomainParticipant:
    """A participant of hydro's DDS transport on ``domain``, loopback-only unless the user
    chose (:func:`apply_default_config`); :class:`SecurityUnavailable` where DDS Security is
    asked for."""
    if security_requested():
        raise SecurityUnavailable(NO_SECURITY)
    apply_default_config()
    from cyclonedds.domain import DomainParticipant

    return DomainParticipant(domain)


def domain_id() -> int:
    """The DDS domain of the graph: ``ROS_DOMAIN_ID`` (0 when unset), as rmw reads it."""
    return int(os.environ.get("ROS_DOMAIN_ID", "0"))


def default_config_path() -> Path:
    """``config/cyclonedds.xml`` of the repo, or of the installed ``hydro_bringup`` share."""
    return find_config("cyclonedds.xml")


def loopback_env(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The variables that make a process loopback-only, those ``environ`` (default: this
    process's) does not set already."""
    env = os.environ if environ is None else environ
    out = {}
    chosen = bool(env.get("CYCLONEDDS_URI"))
    if not chosen:
        out["CYCLONEDDS_URI"] = default_config_path().as_uri()
    # sourcing ROS 2 sets SUBNET where the user set nothing (ros_environment's hook): without
    # a DDS configuration of the user's, that is ROS's default, not the user's choice
    ros_default = not chosen and env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "SUBNET"
    if not env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or ros_default:
        out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return out


def apply_default_config() -> str:
    """Make this process loopback-only (:func:`loopback_env`) unless the user chose another
    configuration; returns ``CYCLONEDDS_URI``."""
    os.environ.update(loopback_env())
    return os.environ["CYCLONEDDS_URI"]


def _loopback(address: str) -> bool:
    try:
        return ipaddress.ip_address(address.split(":")[0]).is_loopback
    except ValueError:
        return address == "localhost"


def _config_text(uri: str) -> str:
    """The XML ``CYCLONEDDS_URI`` names: inline, a ``file://`` URI or a path (the first of
    a comma-separated list)."""
    uri = uri.strip()
    if uri.startswith("<"):
        return uri
    first = uri.split(",")[0].strip()
    path = unquote(urlparse(first).path) if first.startswith("file:") else first
    return Path(path).read_text()


def network_exposure(environ: Mapping[str, str] | None = None) -> str:
    """Why the DDS graph this process joins is reachable from beyond this machine with no
    DDS Security (``""``: loopback only, or secured by SROS2). Judged from the configuration
    ``CYCLONEDDS_URI`` names: an interface other than ``lo``, none named (Cyclone picks a
    network card itself), a peer off loopback, or multicast allowed."""
    env = os.environ if environ is None else environ
    if security_requested(env) and env.get("ROS_SECURITY_STRATEGY", "") == "Enforce":
        return ""
    uri = env.get("CYCLONEDDS_URI", "")
    if not uri:
        if env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST":  # rmw_cyclonedds_cpp
            return ""
        return "no CYCLONEDDS_URI: Cyclone DDS picks a network interface itself"
    try:
        root = ET.fromstring(_config_text(uri))
    except (OSError, ET.ParseError) as exc:
        return f"CYCLONEDDS_URI={uri} unreadable ({exc})"
    where = f"CYCLONEDDS_URI={uri}"

    def find(tag: str) -> list[ET.Element]:
        return [e for e in root.iter() if e.tag.rsplit("}", 1)[-1] == tag]

    interfaces = find("NetworkInterface")
    if not interfaces:
        return f"{where} names no network interface: Cyclone DDS picks one itself"
    for nic in interfaces:
        name, address = nic.get("name", ""), nic.get("address", "")
        if not (name == "lo" or (address and _loopback(address))):
            return f"{where} uses interface {name or address}"
    for peer in find("Peer"):
        if not _loopback(peer.get("address", "")):
            return f"{where} discovers peer {peer.get('address')}"
    for flag in find("AllowMulticast"):
        if (flag.text or "").strip().lower() not in ("false", ""):
            return f"{where} allows multicast"
    return ""
