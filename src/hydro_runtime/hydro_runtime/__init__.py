"""hydro_runtime: node contract, topics, messages, parameters, transports and bags."""
