"""Example inputs shipped with the package: ``builtin/patterns.toml`` (the demo's patterns)."""
