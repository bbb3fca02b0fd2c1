"""The procedural demo creature, its dance and its example drawings."""
