"""Issue 21, class 4: every float option of every command refuses NaN and inf at the edge.

The cases are not a hand-picked list: the click command tree is walked, and each float
option (single or tuple, e.g. --lever-arm X Y Z) of each command gets "nan" and "inf"
beside dummy values for the required arguments. The check runs before the command's
body, so the dummies are never read; the answer must be one line naming the option.
"""

from __future__ import annotations

import enum
import typing

import pytest
import typer

from geovo import cli


def _commands():
    root = typer.main.get_command(cli.app)
    stack = [((), root)]
    while stack:
        path, cmd = stack.pop()
        if hasattr(cmd, "commands"):
            stack.extend(((*path, n), c) for n, c in cmd.commands.items())
        else:
            yield path, cmd


def _types(param) -> list:
    """The Python type of each value the parameter takes (tuple[float, float] -> 2 floats)."""
    ann = param.type_descriptor.annotation
    if typing.get_origin(ann) is tuple:
        return list(typing.get_args(ann))
    return [ann] * max(param.nargs, 1)


def _one(t) -> str:
    if isinstance(t, type) and issubclass(t, enum.Enum):
        return str(next(iter(t)).value)
    if t is int or t is float:
        return "1"
    return "x"


def _dummy(param) -> list[str]:
    return [_one(t) for t in _types(param)]


def _float_options():
    cases = []
    for path, cmd in _commands():
        for p in cmd.params:
            if p.param_type_name == "option" and float in _types(p):
                cases.append((path, cmd, p))
    return cases


FLOAT_OPTIONS = _float_options()


def test_the_walk_finds_the_options_issue_21_names():
    names = {(" ".join(path), p.opts[0]) for path, _, p in FLOAT_OPTIONS}
    for case in (("gps degrade", "--rate-hz"), ("gps degrade", "--noise-m"),
                 ("evaluate", "--lever-arm"), ("georef", "--offset")):
        assert case in names
    assert len(names) >= 30  # 34 when written: the walk sees every command


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
@pytest.mark.parametrize("case", FLOAT_OPTIONS,
                         ids=[f"{' '.join(p)}{o.opts[0]}" for p, _, o in FLOAT_OPTIONS])
def test_float_option_refuses_non_finite(case, bad, monkeypatch, capsys):
    path, cmd, opt = case
    args = [*path]
    for p in cmd.params:
        if p.required and p is not opt:
            args += ([] if p.param_type_name == "argument" else [p.opts[0]]) + _dummy(p)
    values = _dummy(opt)
    values[_types(opt).index(float)] = bad
    args += [opt.opts[0], *values]
    monkeypatch.setattr("sys.argv", ["geovo", *args])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    err = capsys.readouterr().err
    assert ex.value.code in (1, 2), err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert opt.opts[0] in err or any(o in err for o in opt.opts), err
    # geovo's own check ("--x nan: expected a finite number", exit 1), or, where a
    # min/max bound refuses the value first (exit 2), the same words instead of click's
    # "should be greater than or equal to 0", which sends a user looking at the sign
    assert "expected a finite number" in err and bad in err, err
    assert "greater than" not in err and "less than" not in err, err
