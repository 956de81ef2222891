"""DDS Security for the graph: an SROS2 keystore made from ``config/security/policy.xml``,
one enclave per process (``/hydro/NODE``), and what runs a node in its enclave.

The keystore is made by sros2's own keystore API (``sros2.keystore``), run in ROS 2's
Python (the interpreter of the ``ros2`` command), so hydro's environment needs neither
sros2 nor its crypto libraries. Permissions are signed for the ``ROS_DOMAIN_ID`` of the
moment they are made; :func:`check_keystore` refuses a keystore signed for another domain
before any node starts, naming both.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from hydro_runtime.config_paths import find_config

__all__ = [
    "ENCLAVE_ROOT",
    "KeystoreError",
    "check_keystore",
    "default_policy",
    "enclave",
    "init_keystore",
    "node_security",
    "policy_enclaves",
    "secure_env",
]

#: every enclave of the graph lives under this path in the keystore
ENCLAVE_ROOT = "/hydro"

_MAKE = """
import pathlib, sys, warnings
warnings.simplefilter("ignore")
from sros2.keystore import create_enclave, create_keystore, create_permission, is_valid_keystore
keystore, policy = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
if not is_valid_keystore(keystore):
    create_keystore(keystore)
for name in sys.argv[3:]:
    create_enclave(keystore, name)
    create_permission(keystore, name, policy)
    print(name, flush=True)
"""


class KeystoreError(RuntimeError):
    """A keystore that cannot be made or that does not fit the graph."""


def enclave(node: str) -> str:
    """The enclave a node's process runs in."""
    return f"{ENCLAVE_ROOT}/{node}"


def default_policy() -> Path:
    """``config/security/policy.xml`` (the repo's, or the installed share's)."""
    return find_config("security/policy.xml")


def policy_enclaves(policy: Path) -> list[str]:
    """The enclave paths a policy file names, in its order."""
    try:
        root = ET.parse(policy).getroot()
    except (OSError, ET.ParseError) as exc:
        raise KeystoreError(f"{policy}: not a readable policy file ({exc})") from exc
    paths = [e.get("path", "") for e in root.iter("enclave")]
    if not paths or not all(p.startswith("/") for p in paths):
        raise KeystoreError(f"{policy}: no enclaves, or an enclave path not absolute: {paths}")
    return paths


def secure_env(keystore: Path) -> dict[str, str]:
    """The variables that make rcl authenticate, encrypt and check access from
    ``keystore`` (a node without its enclave's files then fails to start)."""
    return {
        "ROS_SECURITY_KEYSTORE": str(Path(keystore).resolve()),
        "ROS_SECURITY_ENABLE": "true",
        "ROS_SECURITY_STRATEGY": "Enforce",
    }


def node_security(
    keystore: Path, node: str, inside: bool = True
) -> tuple[dict[str, str], list[str]]:
    """The variables and ROS arguments that run ``node`` in its enclave of ``keystore``;
    ``inside`` false (the emulated rig, the hardware's stand-in on hydro's DDS transport):
    security off for that process."""
    if not inside:
        return {"ROS_SECURITY_ENABLE": "false"}, []
    return secure_env(keystore), ["--enclave", enclave(node)]


def _ros_python() -> str:
    """The interpreter of ROS 2's ``ros2`` command (the one that has sros2)."""
    ros2 = shutil.which("ros2")
    if ros2 is None:
        raise KeystoreError(
            "the keystore is made with ROS 2's sros2, and ros2 is not on PATH: "
            "source /opt/ros/jazzy/setup.bash"
        )
    first = Path(ros2).read_text(errors="replace").splitlines()[0]
    if not first.startswith("#!"):
        raise KeystoreError(f"{ros2}: no interpreter line")
    return first[2:].strip().split()[0]


def init_keystore(
    keystore: Path,
    policy: Path,
    environ: Mapping[str, str] | None = None,
    say: Callable[[str], None] = lambda _text: None,
) -> list[str]:
    """Make ``keystore`` (or add to it) one enclave per enclave of ``policy``, each with its
    permissions signed for the domain ``environ`` names; returns the enclaves made. A
    folder that holds other files is refused."""
    keystore = Path(keystore)
    names = policy_enclaves(policy)
    if keystore.exists() and any(keystore.iterdir()):
        if not (keystore / "public").is_dir() or not (keystore / "enclaves").is_dir():
            raise KeystoreError(f"{keystore}: a folder of other files, not a keystore")
    env = dict(os.environ if environ is None else environ)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")  # ros_discovery_info allowed
    cmd = [_ros_python(), "-c", _MAKE, str(keystore), str(Path(policy).resolve()), *names]
    # one stream: a full stderr pipe cannot stall the maker while stdout is read
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    made, other = [], []
    assert proc.stdout is not None
    for line in proc.stdout:
        text = line.strip()
        if text in names:  # an enclave made
            made.append(text)
            say(text)
        elif text:
            other.append(text)
    if proc.wait() != 0:
        raise KeystoreError(f"sros2 could not make {keystore}: {(other or ['?'])[-1]}")
    return made


def _signed_domain(keystore: Path, name: str) -> int | None:
    text = (keystore / "enclaves" / name.lstrip("/") / "permissions.xml").read_text()
    found = re.search(r"<id>\s*(\d+)\s*</id>", text)
    return int(found.group(1)) if found else None


def check_keystore(keystore: Path, nodes: Sequence[str], domain: int) -> None:
    """Refuse ``keystore`` for a graph of ``nodes`` on ``domain`` where a node's enclave is
    missing or signed for another domain (each named, with how to make it)."""
    keystore = Path(keystore)
    if not (keystore / "enclaves").is_dir():
        raise KeystoreError(f"{keystore}: not a keystore (hydro keystore init {keystore})")
    for node in nodes:
        name = enclave(node)
        if not (keystore / "enclaves" / name.lstrip("/") / "permissions.p7s").is_file():
            raise KeystoreError(
                f"{keystore}: no enclave {name} for node {node} (hydro keystore init {keystore})"
            )
        signed = _signed_domain(keystore, name)
        if signed is not None and signed != domain:
            raise KeystoreError(
                f"{keystore}: enclave {name} is signed for ROS_DOMAIN_ID {signed}, the graph "
                f"runs on {domain}: make it again with ROS_DOMAIN_ID={domain} hydro keystore "
                f"init {keystore}"
            )
