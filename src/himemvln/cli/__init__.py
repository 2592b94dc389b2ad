"""The ``himemvln`` command."""
