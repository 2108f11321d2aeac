"""Errors, random streams, the plant interface, airframes, files: what every floor stands on."""
