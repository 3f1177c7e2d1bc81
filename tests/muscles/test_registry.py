"""The muscle-model registry: built-ins, errors, third-party entry points, option validation."""

from __future__ import annotations

import math
import re
import sys
import textwrap
from pathlib import Path

import pytest

from histmuscle import muscles
from histmuscle.muscles import registry
from histmuscle.muscles.base import MuscleModel
from histmuscle.muscles.hill import Hill
from histmuscle.muscles.hill_fd import HillFD
from histmuscle.muscles.hill_fd_fe import HillFDFE


@pytest.fixture
def private_registry(monkeypatch: pytest.MonkeyPatch) -> dict:
    """A copy of the registry, so tests may register plugins without leaking them."""
    copy = dict(registry._REGISTRY)
    monkeypatch.setattr(registry, "_REGISTRY", copy)
    return copy


def test_builtins_available() -> None:
    names = muscles.available()
    assert {"hill", "hill_fd", "hill_fd_fe"} <= set(names)
    assert names == sorted(names)
    assert muscles.get_class("hill") is Hill
    assert muscles.get_class("hill_fd") is HillFD
    assert muscles.get_class("hill_fd_fe") is HillFDFE
    assert isinstance(muscles.get("hill_fd_fe"), HillFDFE)


def test_unknown_name_lists_available() -> None:
    with pytest.raises(ValueError) as err:
        muscles.get("no_such_model")
    msg = str(err.value)
    assert "no_such_model" in msg
    for name in ("hill", "hill_fd", "hill_fd_fe"):
        assert name in msg


def test_register_rejects_non_plugin(private_registry: dict) -> None:
    class NotAMuscle:
        pass

    with pytest.raises(TypeError, match="MuscleModel"):
        muscles.register("not_a_muscle")(NotAMuscle)
    with pytest.raises(TypeError):
        muscles.register("an_instance")(Hill())
    assert "not_a_muscle" not in private_registry


def test_register_rejects_duplicate_name(private_registry: dict) -> None:
    class Another(MuscleModel):
        """Another plugin."""

    with pytest.raises(ValueError, match="hill"):
        muscles.register("hill")(Another)
    assert private_registry["hill"] is Hill
    assert Another.name == ""  # not renamed by the failed registration
    # Registering the same class again under its own name is harmless; a new name works.
    muscles.register("hill")(Hill)
    muscles.register("another_test_plugin")(Another)
    assert muscles.get_class("another_test_plugin") is Another
    assert Another.description == "Another plugin."


def _write_plugin_distribution(root: Path, tag: str) -> tuple[str, str]:
    """A minimal installed distribution with two entry points (a class, and a module)."""
    class_mod, reg_mod = f"hm_plugin_cls_{tag}", f"hm_plugin_reg_{tag}"
    (root / f"{class_mod}.py").write_text(
        textwrap.dedent("""
        from histmuscle.muscles.base import MuscleModel

        class Twitchy(MuscleModel):
            '''A third-party plugin: a Hill MTU with one made-up option.'''
            option_defaults = {"twitchiness": 1.0}
            nonnegative_options = ("twitchiness",)
    """)
    )
    (root / f"{reg_mod}.py").write_text(
        textwrap.dedent("""
        from histmuscle.muscles.base import MuscleModel
        from histmuscle.muscles.registry import register

        @register("selfregistered_plugin")
        class SelfRegistered(MuscleModel):
            '''Registers itself when its module is imported.'''
    """)
    )
    dist = root / f"hm_plugin_{tag}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: hm-plugin-{tag}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        f"[{registry.ENTRY_POINT_GROUP}]\n"
        f"twitchy = {class_mod}:Twitchy\n"
        f"selfregistering = {reg_mod}\n"
    )
    return class_mod, reg_mod


def test_entry_point_plugin(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, private_registry: dict
) -> None:
    tag = tmp_path.name.replace("-", "_")
    mods = _write_plugin_distribution(tmp_path, tag)
    monkeypatch.syspath_prepend(str(tmp_path))
    for mod in mods:
        monkeypatch.delitem(sys.modules, mod, raising=False)
    monkeypatch.setattr(registry, "_entry_points_loaded", False)
    assert "twitchy" not in private_registry

    names = muscles.available()
    assert "twitchy" in names and "selfregistered_plugin" in names
    assert {"hill", "hill_fd", "hill_fd_fe"} <= set(names)
    plugin = muscles.get("twitchy", twitchiness=2.5)
    assert isinstance(plugin, MuscleModel) and type(plugin).__name__ == "Twitchy"
    assert plugin.name == "twitchy" and plugin.options["twitchiness"] == 2.5
    assert type(muscles.get("selfregistered_plugin")).__name__ == "SelfRegistered"
    # The plugin's own options are validated like the built-ins'.
    with pytest.raises(ValueError, match="twitchiness"):
        muscles.get("twitchy", twitchiness=-1.0)
    for mod in mods:  # cleanup of the imported plugin modules (monkeypatch restores the rest)
        sys.modules.pop(mod, None)


@pytest.mark.parametrize(
    ("plugin", "options", "option"),
    [
        ("hill", {"bogus": 1.0}, "bogus"),
        ("hill_fd", {"fd_wrok_coefficient": 0.1}, "fd_wrok_coefficient"),
        ("hill_fd", {"fd_work_coefficient": math.nan}, "fd_work_coefficient"),
        ("hill_fd_fe", {"fe_res_a": math.inf}, "fe_res_a"),
        ("hill_fd", {"fd_transient_time_constant_s": -0.1}, "fd_transient_time_constant_s"),
        ("hill_fd_fe", {"fe_dyn_factor": -2.0}, "fe_dyn_factor"),
        ("hill_fd_fe", {"fe_transient_form": "quadratic"}, "fe_transient_form"),
        ("hill_fd_fe", {"fe_k_a": "fast"}, "fe_k_a"),
        ("hill_fd_fe", {"active_threshold": 2.0}, "active_threshold must be in [0, 1)"),
        ("hill_fd", {"active_threshold": 1.0}, "active_threshold must be in [0, 1)"),
        ("hill_fd_fe_smooth", {"active_threshold": -0.1}, "active_threshold"),
        ("hill_fd_fe", {"fe_ascending_limit": 5.0}, "fe_ascending_limit must be in [0.2, 1)"),
        ("hill_fd_fe_smooth", {"fe_ascending_limit": 0.1}, "fe_ascending_limit"),
        ("hill_fd_fe", {"fe_limb_hysteresis": 0.0}, "fe_limb_hysteresis"),
        ("hill_fd_fe_smooth", {"fe_ascending_limit": 1.0}, "fe_ascending_limit"),
    ],
)
def test_option_validation(plugin: str, options: dict, option: str) -> None:
    with pytest.raises(ValueError) as err:
        muscles.get(plugin, **options)
    msg = str(err.value)
    assert option in msg and repr(plugin) in msg, msg


def test_valid_options_accepted() -> None:
    model = muscles.get("hill_fd_fe", fe_transient_form="linear", fe_res_a=-1.5)
    assert model.options["fe_transient_form"] == "linear"
    assert model.options["fe_res_a"] == -1.5
    # Options not given keep their defaults; negative values are fine where allowed (Eq. 4 k_b).
    assert model.options["fe_k_b"] == HillFDFE.option_defaults["fe_k_b"] < 0
    assert "fe_res_a=-1.5" in repr(model)


def test_a_plugin_of_one_class_appears_everywhere(private_registry: dict, capsys) -> None:
    """A plugin added by one registered class (and nothing else) shows in
    ``muscles.available()``, in ``histmuscle plugins`` and, as it declares ``collocation``,
    among ``collocate --muscle-model``'s choices; a plugin that does not declare it is
    refused there."""
    from histmuscle.cli import build_parser, main

    @registry.register("throwaway_hill")
    class Throwaway(MuscleModel):
        """Throwaway Hill plugin of this test."""

        collocation = True

    assert "throwaway_hill" in muscles.available()
    assert main(["plugins"]) == 0
    assert "Throwaway Hill plugin of this test." in capsys.readouterr().out
    args = build_parser().parse_args(
        ["collocate", "--muscle-model", "throwaway_hill", "--out", "unused"]
    )
    assert args.muscle_model == "throwaway_hill"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["collocate", "--muscle-model", "hill_fd_fe", "--out", "x"])
    assert "invalid choice" in capsys.readouterr().err


def test_an_entry_point_plugin_reaches_the_tests_and_the_studies(tmp_path: Path) -> None:
    """A plugin installed as an entry point, with no edit to this repository, is run by the
    parametrised numeric/symbolic test and by a study (Fig. 2's in situ protocols)."""
    import csv
    import os
    import subprocess

    repo = Path(__file__).resolve().parents[2]
    _write_plugin_distribution(tmp_path, "everywhere")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(repo)])}

    def run(*args: str) -> str:
        done = subprocess.run(
            [sys.executable, *args], cwd=repo, env=env, capture_output=True, text=True, timeout=300
        )
        assert done.returncode == 0, done.stdout + done.stderr
        return done.stdout

    said = run(
        "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", "-k", "twitchy",
        "tests/muscles/test_numeric_symbolic.py",
    )  # fmt: skip
    assert re.search(r"(^|\s)2 passed", said), said  # twitchy's two discrete-state variants
    run("studies/insitu_stretches.py", "--plugins", "twitchy", "--out", str(tmp_path / "out"))
    with open(tmp_path / "out" / "insitu_protocols.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows and {r["plugin"] for r in rows} == {"twitchy"}


def test_each_plugin_describes_itself() -> None:
    """A subclass's description is its own docstring's first line, not its parent's."""
    descriptions = [muscles.get_class(name).description for name in muscles.available()]
    assert len(set(descriptions)) == len(descriptions), descriptions
    cls = muscles.get_class("hill_fd_fe")
    assert cls.description == cls.__doc__.strip().splitlines()[0]
