"""Shipped scenario files (*.toml), found through importlib.resources."""
