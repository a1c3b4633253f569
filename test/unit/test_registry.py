"""The registry's refusals: an unknown name, a plugin that fails to import, a class missing a method.

Nothing is installed: each test puts a temporary distribution (``<name>.dist-info`` with METADATA and
entry_points.txt, beside its modules) on ``sys.path`` and re-reads the entry points; the fixture
restores ``sys.path``, ``sys.modules`` and the registry afterwards.
"""
from __future__ import annotations

import importlib
import sys
import textwrap
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pytest

from dvsa_control import registry
from dvsa_control.controller import Clutch
from dvsa_control.registry import InvalidControllerError, UnknownControllerError
from dvsa_control.trajectory import Reference
from dvsa_sim.model import ActuatorParams

BUILT_INS = ("ctc", "lqr", "mpc")
DIST = "dvsa-test-plugins"

GOOD = '''
from dvsa_control.controller import ControllerBase, Parameter
import numpy as np

class Hold(ControllerBase):
    """Commands a constant torque: enough to show it was built from its parameters."""
    parameters = (Parameter("torque", 1.5, "constant T_in [N*m]", minimum=-35.0, maximum=35.0),)

    def __init__(self, params, dt, *, underactuated=False, warn=None, torque=1.5):
        self.torque, self.underactuated = torque, underactuated

    def update(self, t, q, ref, clutch, status=None):
        return np.array([self.torque, 0.0])
'''
BROKEN = "import dvsa_no_such_module_for_the_test  # noqa: F401\n"
INCOMPLETE = '''
class NoReset:
    """update and parameters, but neither reset nor on_switch nor from_parameters."""
    parameters = ()

    def update(self, t, q, ref, clutch, status=None):
        return [0.0, 0.0]
'''


@pytest.fixture
def plugins(tmp_path: Path) -> Iterator[Callable[..., None]]:
    """``plugins(name=(module, source, "module:Class"), ...)``: register those entry points."""
    modules: list[str] = []

    def install(**entries: tuple[str, str, str]) -> None:
        info = tmp_path / f"{DIST.replace('-', '_')}-0.1.dist-info"
        info.mkdir(exist_ok=True)
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {DIST}\nVersion: 0.1\n")
        lines = [f"[{registry.GROUP}]"]
        for name, (module, source, target) in entries.items():
            (tmp_path / f"{module}.py").write_text(textwrap.dedent(source))
            modules.append(module)
            lines.append(f"{name} = {target}")
        (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
        importlib.invalidate_caches()
        registry.refresh()

    sys.path.insert(0, str(tmp_path))
    try:
        yield install
    finally:
        sys.path.remove(str(tmp_path))
        for module in modules:
            sys.modules.pop(module, None)
        importlib.invalidate_caches()
        registry.refresh()


def test_the_built_ins_are_registered_and_nothing_is_broken():
    assert set(BUILT_INS) <= set(registry.names())
    assert registry.broken() == {}


def test_an_unknown_name_is_refused_with_the_registered_ones():
    with pytest.raises(UnknownControllerError) as err:
        registry.get("pid")
    message = str(err.value)
    assert "unknown controller 'pid'" in message
    assert "registered: " + ", ".join(registry.names()) in message
    with pytest.raises(UnknownControllerError, match="registered: .*lqr"):
        registry.make_controller("pid", ActuatorParams(), 1e-3)


def test_an_unknown_parameter_is_refused_with_the_controllers_parameters():
    with pytest.raises(registry.RegistryError, match=r"no parameter 'gain'; its parameters: Q, R, "):
        registry.make_controller("lqr", ActuatorParams(), 1e-3, gain=3.0)


def test_a_plugin_from_outside_the_project_registers_like_a_built_in(plugins):
    plugins(hold=("dvsa_test_hold", GOOD, "dvsa_test_hold:Hold"))
    assert registry.names() == tuple(sorted((*BUILT_INS, "hold")))
    ctrl = registry.make_controller("hold", ActuatorParams(), 1e-3, torque=2.0)
    u = ctrl.update(0.0, np.zeros(4), Reference.hold(np.zeros(2)), Clutch(7))
    assert np.array_equal(u, [2.0, 0.0])
    assert registry.defaults("hold") == {"torque": 1.5}


def test_a_plugin_that_fails_to_import_is_reported_and_the_others_still_load(plugins):
    plugins(hold=("dvsa_test_hold", GOOD, "dvsa_test_hold:Hold"),
            broken=("dvsa_test_broken", BROKEN, "dvsa_test_broken:Controller"))
    report = registry.broken()
    assert set(report) == {"broken"}
    # Which entry point, of which package, and the error as raised.
    assert report["broken"].startswith(f"entry point broken = dvsa_test_broken:Controller (package {DIST})")
    assert "ModuleNotFoundError" in report["broken"] and "dvsa_no_such_module_for_the_test" in report["broken"]
    assert registry.names() == tuple(sorted((*BUILT_INS, "hold")))
    with pytest.raises(UnknownControllerError, match="registered but failed to load: entry point broken"):
        registry.get("broken")
    with pytest.raises(UnknownControllerError, match=r"\(failed to load: broken\)"):
        registry.get("pid")
    # The others still build and run.
    for kind in ("lqr", "hold"):
        u = registry.make_controller(kind, ActuatorParams(), 1e-3).update(
            0.0, np.zeros(4), Reference.hold(np.zeros(2)), Clutch(7))
        assert np.all(np.isfinite(u))


def test_a_class_missing_methods_is_refused_naming_each_missing_part(plugins):
    plugins(incomplete=("dvsa_test_incomplete", INCOMPLETE, "dvsa_test_incomplete:NoReset"))
    report = registry.broken()["incomplete"]
    assert "InvalidControllerError" in report
    assert "controller 'incomplete' (dvsa_test_incomplete.NoReset) does not implement the controller protocol" in report
    for missing in ("method reset()", "method on_switch(old, new, t)", "classmethod from_parameters("):
        assert missing in report
    assert "method update(" not in report  # it has update: only what is missing is named
    assert "incomplete" not in registry.names()


def test_check_class_refuses_parameters_that_are_not_parameter_objects():
    class Loose(registry.get("lqr")):
        parameters = ({"name": "kp", "default": 1.0},)

    with pytest.raises(InvalidControllerError, match="parameters must all be dvsa_control.controller.Parameter"):
        registry.check_class(Loose, "loose")
    with pytest.raises(InvalidControllerError, match=r"missing method update\(t, q, ref, clutch, status\)"):
        registry.check_class(object, "bare")
