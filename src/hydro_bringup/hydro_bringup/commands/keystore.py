"""``hydro keystore init DIR``: the graph's DDS Security keystore, one enclave per process,
with the permissions of ``config/security/policy.xml`` (docs/safety.md)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rich.markup import escape

from ..ui import console

__all__ = ["register"]


def cmd_keystore_init(args: argparse.Namespace) -> int:
    """Make the keystore and print what it holds and how to use it."""
    from hydro_runtime.dds.config import domain_id

    from ..security import KeystoreError, default_policy, init_keystore

    policy = Path(args.policy) if args.policy else default_policy()
    keystore = Path(args.dir)
    console.print(f"keystore {escape(str(keystore))}: enclaves of {escape(str(policy))}, "
                  f"permissions signed for ROS_DOMAIN_ID {domain_id()}")  # fmt: skip
    try:
        made = init_keystore(keystore, policy, say=lambda name: console.print(f"  {name}"))
    except KeystoreError as exc:
        console.print(f"[red]{escape(str(exc))}[/red]")
        return 2
    console.print(
        f"{len(made)} enclaves. Run the graph in them with\n"
        f"  hydro launch sim --secure {escape(str(keystore))}\n"
        f"  ros2 launch hydro_bringup sim.launch.py secure:=true keystore:={escape(str(keystore))}"
    )
    return 0


def register(sub: Any) -> None:
    """Add ``hydro keystore`` to the CLI's subparsers."""
    p = sub.add_parser(
        "keystore",
        help="DDS Security: make the graph's SROS2 keystore (needs ROS 2 sourced)",
        description="A keystore for `hydro launch --secure` and the launch files' secure:=true: "
        "a CA, and one enclave per process (/hydro/NODE) with the permissions of the policy "
        "file (default config/security/policy.xml: only the servo, the experiment and the "
        "calibration publish /valve/command; only the operator's enclave arms, resets or "
        "changes a lifecycle state). Permissions are signed for the ROS_DOMAIN_ID of the "
        "moment: make them again for another domain. Run again on an existing keystore, it "
        "keeps the CA and renews every enclave.",
    )
    verbs = p.add_subparsers(dest="verb", required=True)
    init = verbs.add_parser("init", help="make DIR (or renew its enclaves)")
    init.add_argument("dir", help="the keystore folder")
    init.add_argument("--policy", default=None, help="an SROS2 policy file (default: the rig's)")
    init.set_defaults(func=cmd_keystore_init)
