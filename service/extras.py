"""The optional dependencies a flight computer goes without: the error that names the
extra to install (pyproject.toml [project.optional-dependencies])."""

from __future__ import annotations


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message says which extra brings it."""

    @classmethod
    def of(cls, package: str, extra: str) -> MissingExtra:
        return cls(f"{package} is not installed: pip install 'shadowwing[{extra}]'")
