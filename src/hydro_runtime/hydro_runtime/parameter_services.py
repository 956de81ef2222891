"""A node's parameters as ROS 2 parameter services (``ros2 param get/set/list/describe``),
for a transport that has none of its own (hydro's DDS; rclpy declares them on its node).

Values are the node's :attr:`~hydro_runtime.node.Node.params`; a set goes through
:meth:`~hydro_runtime.node.Node.retune`, so only tunable parameters change, checked against
their specs, and a refusal comes back with its reason, as from rclpy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .messages import parameter_value, typestore, value_of
from .node import Node
from .services import PARAMETER_SERVICES, Service

__all__ = ["serve_parameters"]

#: rcl_interfaces/msg/ParameterType of each ParamSpec kind
_TYPES = {"bool": 1, "int": 2, "float": 3, "str": 4, "float_list": 8, "str_list": 9}


def serve_parameters(
    service: Callable[[Service, Callable[[Any], Any]], None],
    node: Node,
    changed: Callable[[dict[str, Any]], None] | None = None,
) -> None:
    """Declare ``node``'s parameter services through ``service`` (the context's);
    ``changed(values)``: after each change taken (``/parameter_events``)."""
    types = typestore().types
    specs = {s.name: s for s in node.SPECS}
    by_name = {s.name.removeprefix("rcl_interfaces/srv/"): s for s in PARAMETER_SERVICES}
    result_t = types["rcl_interfaces/msg/SetParametersResult"]

    def response(srv: str, **fields: Any) -> Any:
        return types[by_name[srv].response_type](**fields)

    def get(req: Any) -> Any:
        return response(
            "get_parameters",
            values=[parameter_value(node.params.get(n)) for n in req.names],
        )

    def take(changes: dict[str, Any]) -> str:
        """Retune; a change taken is reported with the values the node took."""
        why = node.retune(changes)
        if not why and changed is not None:
            changed({k: node.params[k] for k in changes})
        return why

    def set_each(req: Any) -> Any:  # rclpy's semantics: each parameter on its own
        results = []
        for p in req.parameters:
            why = take({p.name: value_of(p.value)})
            results.append(result_t(successful=not why, reason=why))
        return response("set_parameters", results=results)

    def set_atomically(req: Any) -> Any:
        why = take({p.name: value_of(p.value) for p in req.parameters})
        result = result_t(successful=not why, reason=why)
        return response("set_parameters_atomically", result=result)

    def listed(req: Any) -> Any:
        names = sorted(
            n for n in node.params if not req.prefixes or any(n.startswith(p) for p in req.prefixes)
        )
        result = types["rcl_interfaces/msg/ListParametersResult"](names=names, prefixes=[])
        return response("list_parameters", result=result)

    def describe(req: Any) -> Any:
        descriptor_t = types["rcl_interfaces/msg/ParameterDescriptor"]
        out = []
        for n in req.names:
            spec = specs.get(n)
            out.append(
                descriptor_t(
                    name=n,
                    type=_TYPES.get(spec.kind, 0) if spec is not None else 0,
                    description=spec.described() if spec is not None else "",
                    additional_constraints=spec.allowed() if spec is not None else "",
                    read_only=spec is None or not spec.tunable,
                    dynamic_typing=False,
                    floating_point_range=[],
                    integer_range=[],
                )
            )
        return response("describe_parameters", descriptors=out)

    def kinds(req: Any) -> Any:
        import numpy as np

        found = [_TYPES.get(specs[n].kind, 0) if n in specs else 0 for n in req.names]
        return response("get_parameter_types", types=np.asarray(found, dtype=np.uint8))

    handlers = {
        "get_parameters": get,
        "set_parameters": set_each,
        "set_parameters_atomically": set_atomically,
        "list_parameters": listed,
        "describe_parameters": describe,
        "get_parameter_types": kinds,
    }
    for srv in PARAMETER_SERVICES:
        service(srv, handlers[srv.name])
