"""Envelope files, one ``<model>.yaml`` per aircraft model (data only)."""
