"""The `maaip` command as a whole (each command's own tests sit with its stage)."""

from __future__ import annotations

from importlib.metadata import version

from typer.testing import CliRunner

from maaip.cli import app


def test_version_is_the_installed_package_version() -> None:
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout.strip() == f"maaip {version('maaip')}"
    assert version("maaip").count(".") == 2  # from pyproject.toml, e.g. 0.1.0
