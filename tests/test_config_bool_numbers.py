"""A boolean is refused where a number is expected, by every StrictModel of the core and the
plugins: pydantic's lax mode read ``top_k: yes`` as 1 and ``nms_radius: false`` as 0.0."""

from __future__ import annotations

import importlib
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import pytest
from _cli_helpers import REPO, error_line, run_main
from pydantic import ValidationError

from gentlegrasp.config import StrictModel

MODULES = [
    "gentlegrasp.config",
    "gentlegrasp.demo",
    "gentlegrasp.world.scene",
    "gentlegrasp.default_plugins.estimators",
    "gentlegrasp.default_plugins.sensors",
    "gentlegrasp_fge._options",
    "gentlegrasp_pix2pix._config",
    "gentlegrasp_pix2pix._estimator",
    "gentlegrasp_pybullet._config",
    "gentlegrasp_mujoco._config",
]


def _strict_models() -> list[type[StrictModel]]:
    for m in MODULES:
        importlib.import_module(m)
    found: set[type[StrictModel]] = set()
    todo = list(StrictModel.__subclasses__())
    while todo:
        c = todo.pop()
        found.add(c)
        todo += c.__subclasses__()
    return sorted((c for c in found if c.__module__ in MODULES), key=lambda c: c.__qualname__)


def _plain_number(tp: Any) -> str | None:
    """``int`` / ``float`` / ``X | None`` of them (written out here, apart from the code)."""
    args = set(typing.get_args(tp)) - {type(None)} or {tp}
    if args == {float} or args == {int, float}:
        return "a number"
    return "an integer" if args == {int} else None


NUMBER_FIELDS = [
    (model, name, kind)
    for model in _strict_models()
    for name, f in model.model_fields.items()
    if (kind := _plain_number(f.annotation)) is not None
]


def test_the_models_of_core_and_every_plugin_are_covered():
    owners = {m.__module__ for m, _, _ in NUMBER_FIELDS}
    assert owners >= set(MODULES) - {"gentlegrasp.demo"}, owners  # the demo adds no number
    names = {(m.__name__, n) for m, n, _ in NUMBER_FIELDS}
    assert {
        ("FGEOptions", "top_k"),
        ("FGEOptions", "nms_radius"),
        ("OutputConfig", "top_k"),
    } <= names
    assert ("Pix2StiffnessConfig", "threads") in names  # int | None


@pytest.mark.parametrize(
    "model, name, kind", NUMBER_FIELDS, ids=[f"{m.__name__}.{n}" for m, n, _ in NUMBER_FIELDS]
)
@pytest.mark.parametrize("value", [True, False])
def test_a_boolean_for_a_number_field_is_refused(model, name, kind, value):
    with pytest.raises(ValidationError) as e:
        model.model_validate({name: value})
    mine = [err for err in e.value.errors() if err["loc"] == (name,)]
    assert len(mine) == 1, e.value.errors()
    assert f"expected {kind}, got the boolean {str(value).lower()}" in mine[0]["msg"]


@pytest.mark.parametrize(
    "model, options, expected",
    [
        ("gentlegrasp_fge._options.FGEOptions", {"heights": [0.01, True]}, "heights: expected a number at [1], got the boolean true"),
        ("gentlegrasp_fge._options.FGEOptions", {"roi": [0, 0, False, 9]}, "roi: expected an integer at [2], got the boolean false"),
        ("gentlegrasp_fge._options.FGEOptions", {"top_k": True}, "top_k: expected an integer, got the boolean true"),
    ],
)  # fmt: skip
def test_validate_model_names_the_key_and_the_position_in_one_line(model, options, expected):
    from gentlegrasp.config import validate_model
    from gentlegrasp.errors import ConfigError

    mod, _, cls = model.rpartition(".")
    with pytest.raises(ConfigError) as e:
        validate_model(getattr(importlib.import_module(mod), cls), options, where="s.yaml: scorer")
    assert str(e.value) == f"s.yaml: scorer.{expected}"


class _Mixed(StrictModel):
    flag: bool = False
    count: int | None = None
    either: int | bool = 0
    anything: Any = None
    mode: Literal[True, "auto"] = "auto"
    table: dict[str, Any] = {}
    ratio: float = 0.5


def test_booleans_stay_where_a_boolean_is_allowed():
    m = _Mixed(flag=True, either=True, anything=False, mode=True, table={"a": True}, count=None)
    assert (m.flag, m.either, m.anything, m.mode, m.table, m.count) == (
        True, True, False, True, {"a": True}, None,
    )  # fmt: skip
    assert _Mixed(count=3, ratio=1).model_dump()["ratio"] == 1.0
    with pytest.raises(ValidationError, match="expected a number, got the boolean false"):
        _Mixed(ratio=False)


class _Sub(StrictModel):
    x: int = 0
    on: bool = False


class _Containers(StrictModel):
    seq: Sequence[float] = ()
    table: Mapping[str, int] = {}
    either: list[int] | tuple[int, int] = []
    deep: Mapping[str, Sequence[float]] = {}
    maybe: typing.Optional[typing.Sequence[int]] = None  # noqa: UP045 (the typing spelling)
    pick: _Sub | dict[str, int] = {}
    flags: list[int] | list[bool] = []
    loose: Sequence[Any] = ()
    sub: _Sub | None = None


@pytest.mark.parametrize(
    "options, expected",
    [
        ({"seq": [True]}, "seq: expected a number at [0], got the boolean true"),
        ({"table": {"x": True}}, "table: expected an integer at .x, got the boolean true"),
        ({"either": [True]}, "either: expected an integer at [0], got the boolean true"),
        ({"either": [1, False]}, "either: expected an integer at [1], got the boolean false"),
        ({"deep": {"k": [0.5, True]}}, "deep: expected a number at .k[1], got the boolean true"),
        ({"maybe": [3, True]}, "maybe: expected an integer at [1], got the boolean true"),
        ({"pick": {"x": True}}, "pick: expected an integer at .x, got the boolean true"),
    ],
)
def test_abc_containers_and_unions_of_containers_refuse_a_boolean(options, expected):
    """``Sequence[float]``, ``Mapping[str, int]`` and ``list[int] | tuple[int, int]`` read
    ``[true]`` as ``[1.0]`` / ``{x: 1}`` / ``[1]`` before (review 9 defect 10)."""
    from gentlegrasp.config import validate_model
    from gentlegrasp.errors import ConfigError

    with pytest.raises(ConfigError) as e:
        validate_model(_Containers, options, where="p.yaml: scorer")
    assert str(e.value) == f"p.yaml: scorer.{expected}"


def test_abc_containers_keep_booleans_where_a_member_takes_them():
    m = _Containers(flags=[True], loose=[True, 2], pick={"on": True}, seq=(0.5, 2), table={"a": 1})
    assert m.flags == [True] and list(m.loose) == [True, 2] and m.pick == _Sub(on=True)
    assert list(m.seq) == [0.5, 2.0] and dict(m.table) == {"a": 1}
    with pytest.raises(ValidationError, match="got the boolean true") as e:
        _Containers(sub={"x": True})  # only the model could take it: it says so itself
    assert e.value.errors()[0]["loc"] == ("sub", "x")


PIPELINE = (REPO / "configs" / "pipeline.yaml").read_text()
#: what an option error adds to name the stage and its plugin (review 29 D8)
SCORER = " (scorer 'stiffness_fge', plugin fge (gentlegrasp 0.1.0))"
SENSOR = " (sensor 'sr305', plugin gentlegrasp.sensors (gentlegrasp 0.1.0))"


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ("rerank_pool: 10}", "rerank_pool: 10, top_k: yes}", "scorer.top_k: expected an integer, got the boolean true" + SCORER),
        ("force: 62.5", "force: true", "execute.force: expected a number, got the boolean true"),
        ("top_k: 5}", "top_k: no}", "output.top_k: expected an integer, got the boolean false"),
        ("256, seed: 0}", "256, seed: true}", "sensor.seed: expected an integer, got the boolean true" + SENSOR),
    ],
)  # fmt: skip
@pytest.mark.parametrize("command", ["validate", "run"])
def test_validate_and_run_refuse_a_boolean_for_a_number(
    tmp_path: Path, capsys, command, old, new, expected
):
    assert old in PIPELINE
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(PIPELINE.replace(old, new, 1))
    out = tmp_path / "out"
    args = [command, cfg] + (["--out", out] if command == "run" else [])
    line = error_line(*run_main(args, capsys))
    assert line == f"error: {cfg}: {expected}"
    assert not out.exists()


def test_evaluate_grasps_refuses_a_boolean_in_a_scorer_file(tmp_path: Path, capsys):
    scorer = tmp_path / "scorer.yaml"
    scorer.write_text("type: fge\nnms_radius: true\n")
    out = tmp_path / "out"
    args = ["evaluate", "grasps", "--backend", "pybullet", "--scorer", scorer, "--out", out]
    line = error_line(*run_main(args, capsys))
    assert line == (
        f"error: {scorer}: nms_radius: expected a number, got the boolean true "
        "(scorer 'fge', plugin fge (gentlegrasp 0.1.0))"
    )
    assert not out.exists()
