"""The Foxglove viewer: a WebSocket server fed from the graph (node) or a bag (replay)."""

__all__ = ["how_to_open"]


def how_to_open(url: str) -> str:
    """What a person does in Foxglove to watch ``url`` (the console line of every command
    that starts a viewer)."""
    return (
        f"Foxglove: open {url} (Open connection -> Foxglove WebSocket; Layout -> Import from "
        "file -> config/foxglove/rig.json)"
    )
