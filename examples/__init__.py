"""Example tasks and robots for the PHER stack, written to be copied (see examples/README.md)."""
