"""maaip: motion capture to multi-agent adversarial imitation of fighters."""

__version__ = "0.1.0"
