"""The ``cautery`` command line."""
