"""Sub-commands of `rhino`, one module each, each with `register(subparsers)`."""
