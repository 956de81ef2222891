"""The Foxglove viewer: a WebSocket server fed from the graph (node) or a bag (replay)."""
