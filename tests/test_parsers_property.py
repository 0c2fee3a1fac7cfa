"""The source-spec and ``--set`` parsers on any string (issue 35): a parsed value or one
``error:`` line with exit code 2, never a traceback. Hypothesis draws the strings, from
the grammar's pieces (kinds, presets, keys, ``@``, ``?``, ``&``, ``=``) and from anything."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from online_trav.cli import app
from online_trav.config import Config, ConfigError, load_config
from online_trav.sources import KEYS, SourceError, parse_spec

runner = CliRunner()
PIECES = st.sampled_from(
    [*(f"{k}:" for k in KEYS), *(k for keys in KEYS.values() for k in keys), "unpaved",
     "snowy", "night", ",", "@", "@3", "?", "&", "=", "seed=1", "rate=0", "rate=-1", "1e400",
     "nan", ".", "/", "~", "%", "[", "]", "{", ":", "model.", "online.", "image_height",
     "lr", "true", "null", "-", " ", "\x00", "é"]
)
TEXT = st.one_of(st.lists(PIECES, max_size=8).map("".join), st.text(max_size=40))
EXAMPLES = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@pytest.fixture(scope="module", autouse=True)
def empty_cwd(tmp_path_factory):
    """Relative targets are looked up in an empty folder, not the checkout."""
    before = Path.cwd()
    os.chdir(tmp_path_factory.mktemp("cwd"))
    yield
    os.chdir(before)


def _one_line_or_success(result) -> None:
    assert "Traceback" not in result.output, result.output
    assert result.exit_code in (0, 2), (result.exit_code, result.output, result.exception)
    if result.exit_code == 2:
        errors = [x for x in result.output.splitlines() if x.startswith("error: ")]
        assert len(errors) == 1, result.output


@EXAMPLES
@given(TEXT)
def test_parse_spec_parses_or_says_what_is_wrong(spec):
    try:
        scheme, target, params = parse_spec(spec)
    except SourceError as exc:
        assert "\n" not in str(exc) or "\n" in spec  # a line break of the user's own
        return
    assert scheme in KEYS and target and set(params) <= set(KEYS[scheme])


@EXAMPLES
@given(TEXT)
def test_any_source_spec_is_opened_or_one_error_line(spec):
    _one_line_or_success(runner.invoke(app, ["info", "--stop", "1", "--", spec]))


@EXAMPLES
@given(TEXT)
def test_set_parses_or_raises_a_config_error(assignment):
    try:
        assert isinstance(load_config(None, [assignment]), Config)
    except ConfigError as exc:
        assert "\n" not in str(exc) or "\n" in assignment


@EXAMPLES
@given(TEXT)
def test_any_set_is_taken_or_one_error_line(assignment):
    result = runner.invoke(app, ["info", "synthetic:unpaved", "--stop", "1", "--json",
                                 f"--set={assignment}"])
    _one_line_or_success(result)
