"""Host sub-commands of the ``watchpose`` CLI, one module each with ``register(subparsers)``."""
