"""The built-in scenarios: TOML files shipped as package data (docs/scenarios.md)."""
