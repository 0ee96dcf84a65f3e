"""The ``formation`` command line: thin glue over guidance, fdm and mavlink_bridge."""
