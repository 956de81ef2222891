"""One module per ``hydro`` command that has outgrown ``cli.py``; each exposes ``register``."""
