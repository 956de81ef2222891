"""``hydro tune-live`` against a node on hydro's DDS transport (no ROS 2 needed): a change
taken all at once, a refusal that changes nothing, each answer printed; a node that is not
there says so."""

from __future__ import annotations

import threading
import time

from hydro_bringup.cli import main
from hydro_model import ParamSpec
from hydro_runtime.dds.transport import DdsTransport

from ..hydro_runtime.test_parameter_services import _Tunable as _Gain

DOMAIN = 57


class _Tunable(_Gain):
    """A gain, a read-only mode and a tunable list."""

    SPECS = (*_Gain.SPECS, ParamSpec("limit", "float_list", "N", "a window", 0.0, 1e3,
                                     tunable=True))  # fmt: skip


def test_tune_live_sets_all_or_none_and_prints_the_answer(monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(DOMAIN))
    node = _Tunable({"rate_hz": 100.0, "gain": 1.0, "limit": [1.0, 2.0], "mode": "a"})
    transport = DdsTransport(node, domain_id=DOMAIN, process_name="test_tune_live")
    codes: list[int] = []
    seen: list[dict] = []

    def calls() -> None:
        try:
            codes.append(main(["tune-live", "/tunable", "gain=20", "limit=[0.5, 3.0]",
                               "--wait", "20"]))  # fmt: skip
            seen.append(dict(node.params))
            codes.append(main(["tune-live", "tunable", "gain=30", "mode=b", "--wait", "20"]))
            seen.append(dict(node.params))
            codes.append(main(["tune-live", "tunable", "gain=500", "--wait", "20"]))
            codes.append(main(["tune-live", "tunable", "gain", "--wait", "20"]))
        finally:
            transport.stop()

    t = threading.Thread(target=calls)
    t.start()
    transport.spin(120.0)
    t.join()
    out = capsys.readouterr().err  # the answers: on the console (stderr)
    assert codes == [0, 1, 1, 2], out
    assert seen[0]["gain"] == 20.0 and seen[0]["limit"] == [0.5, 3.0]
    assert seen[1]["gain"] == 20.0 and seen[1]["mode"] == "a"  # all or none
    assert "/tunable: gain = 20, limit = [0.5, 3.0] taken" in out
    assert "refused, nothing changed" in out and "read-only" in out
    assert "500" in out.split("refused, nothing changed")[-1]  # the range named
    assert "expected NAME=VALUE" in out


def test_tune_live_names_a_node_that_is_not_there(monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(DOMAIN + 1))
    t0 = time.monotonic()
    assert main(["tune-live", "nobody", "gain=2", "--wait", "0.5"]) == 1
    assert time.monotonic() - t0 < 30
    assert "no node /nobody offers its parameters" in capsys.readouterr().err
