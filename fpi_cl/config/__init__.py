"""Configuration: the YAML schemas of solves, scenes and validation studies."""
