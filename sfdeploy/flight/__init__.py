"""The flight loop, its safety monitor and the fly session that wires them together."""
