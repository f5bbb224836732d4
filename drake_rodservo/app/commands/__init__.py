"""The bodies of the `rodservo` commands, a module per kind, each with its parsers."""
