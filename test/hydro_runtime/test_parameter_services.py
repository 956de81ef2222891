"""The parameter services a transport without its own serve (hydro's DDS): ros2 param's
get and set through Node.retune, and each change taken reported (/parameter_events)."""

from __future__ import annotations

from hydro_model import ParamSpec
from hydro_runtime.messages import parameter_value, typestore
from hydro_runtime.node import Node
from hydro_runtime.parameter_services import serve_parameters


class _Tunable(Node):
    NAME = "tunable"
    SPECS = (
        ParamSpec("rate_hz", "float", "Hz", "rate", 1.0, 1e4),
        ParamSpec("gain", "float", "1/s", "a gain", 0.0, 100.0, tunable=True),
        ParamSpec("mode", "str", "", "read-only", choices=("a", "b")),
    )

    def setup(self, ctx):
        del ctx

    def tick(self):
        pass

    def apply_tuning(self, params):
        del params
        return ""


def _served():
    node = _Tunable({"rate_hz": 100.0, "gain": 1.0, "mode": "a"})
    handlers, events = {}, []
    serve_parameters(lambda svc, fn: handlers.__setitem__(svc.name, fn), node, events.append)
    return node, handlers, events


def _set(handlers, name, value, atomically=False):
    t = typestore().types
    param = t["rcl_interfaces/msg/Parameter"](name=name, value=parameter_value(value))
    srv = "set_parameters_atomically" if atomically else "set_parameters"
    req_t = t[
        f"rcl_interfaces/srv/{'SetParametersAtomically' if atomically else 'SetParameters'}_Request"
    ]
    return handlers[srv](req_t(parameters=[param]))


def test_a_change_taken_is_reported_and_a_refused_one_is_not():
    node, handlers, events = _served()
    res = _set(handlers, "gain", 20.0)
    assert res.results[0].successful and node.params["gain"] == 20.0
    assert events == [{"gain": 20.0}]
    bad = _set(handlers, "mode", "b")  # read-only
    assert not bad.results[0].successful and "read-only" in bad.results[0].reason
    out_of_range = _set(handlers, "gain", 500.0, atomically=True)
    assert not out_of_range.result.successful
    assert events == [{"gain": 20.0}] and node.params["gain"] == 20.0
    assert _set(handlers, "gain", 3.0, atomically=True).result.successful
    assert events == [{"gain": 20.0}, {"gain": 3.0}]
