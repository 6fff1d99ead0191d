"""Issue 21: the house's rules that a grep can check.

- No module outside ``kneesim_core`` spells how many gait phases there are (or the
  impedance array's 4 x 3): every count, shape and per-phase table derives from
  ``kneesim_core.phases``, so adding a phase is a change to the core and to the
  YAML files keyed by phase.
- No algorithm module imports rclpy at module level: only node modules
  (``*_node.py``), the core's ``node_support`` and the ROS tools of ``kneesim`` do.
- ``kneesim`` imports at module top; an import inside a function is deferred on purpose and
  says why, and the command line's parser loads none of the heavy packages (the subcommand's
  module is imported when it runs).
- The names the command line offers (detectors, experiments) are the names the code builds.
"""

from __future__ import annotations

import ast
import io
import re
import subprocess
import sys
import tokenize
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PHASE_COUNT = re.compile(
    r"range\(4\)|reshape\(4\b|(zeros|full|ones|empty)\(\(?4\b|[!=]= \(4, \d\)|%\s*4\b|N_PHASES\s*=\s*4\b"
    r"|\(0(\.0)?, 1(\.0)?, 2(\.0)?, 3(\.0)?\)|\]\s*\*\s*4\b|subplots\(4\b|\[:12\]")
PHASE_NAMES_COPY = re.compile(r"""\(\s*["']STF["'],\s*["']STE["'],\s*["']SWF["'],\s*["']SWE["']\s*\)""")


def code_only(source: str) -> list[str]:
    """The lines of ``source`` with its strings and comments blanked out (docstrings may say "4 x 3")."""
    lines = source.splitlines()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        text_like = (tokenize.STRING, tokenize.COMMENT, getattr(tokenize, "FSTRING_MIDDLE", tokenize.STRING))
        if tok.type not in text_like:
            continue
        (r0, c0), (r1, c1) = tok.start, tok.end
        for r in range(r0, r1 + 1):
            line = lines[r - 1]
            start, end = (c0 if r == r0 else 0), (c1 if r == r1 else len(line))
            lines[r - 1] = line[:start] + " " * (end - start) + line[end:]
    return lines


def modules(exclude: str) -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if exclude not in p.parts and "build" not in p.parts)


def test_no_module_outside_the_core_spells_the_phase_count():
    found = []
    for path in modules("kneesim_core"):
        source = path.read_text()
        found += [f"{path.relative_to(SRC)}:{n}: {line.strip()}"
                  for n, line in enumerate(code_only(source), 1) if PHASE_COUNT.search(line)]
        found += [f"{path.relative_to(SRC)}: a copy of PHASE_NAMES" for _ in PHASE_NAMES_COPY.finditer(source)]
    assert not found, "derive these from kneesim_core.phases:\n" + "\n".join(found)


def test_the_scan_finds_what_it_is_for():
    """The scan itself can fail: it sees a spelled count in code and ignores one in a docstring."""
    flagged = [line.strip() for line in code_only('"""shape (4, 3)"""\nx = np.zeros((4, 3))  # 4 phases\n')
               if PHASE_COUNT.search(line)]
    assert flagged == ["x = np.zeros((4, 3))"]


def test_algorithm_modules_do_not_import_rclpy():
    # At module level: a lazy import inside a function (contract.qos_profile) is fine.
    ros = re.compile(r"^(import rclpy|from rclpy\b)", re.M)
    allowed = {"node_support.py"}
    offenders = [str(p.relative_to(SRC)) for p in modules("build") if ros.search(p.read_text())
                 and not p.name.endswith("_node.py") and p.name not in allowed and "ros_tools" not in p.parts]
    assert not offenders, offenders


def test_kneesim_imports_inside_functions_are_deferred_on_purpose():
    """Each function of ``src/kneesim`` that imports says in a comment why ("deferred ...")."""
    unexplained = []
    for path in sorted((SRC / "kneesim" / "kneesim").rglob("*.py")):
        source = path.read_text()
        for function in ast.walk(ast.parse(source)):
            if not isinstance(function, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            imports = [n for n in ast.walk(function) if isinstance(n, ast.Import | ast.ImportFrom)]
            if imports and "deferred" not in (ast.get_source_segment(source, function) or "").lower():
                unexplained += [f"{path.relative_to(SRC)}:{n.lineno}: {ast.unparse(n)}" for n in imports]
    assert not unexplained, "move to the module top, or say why it is deferred:\n" + "\n".join(unexplained)


def test_the_command_line_parser_loads_no_heavy_package():
    """``kneesim --help`` builds the whole parser without the plant, controllers, tuner, ROS or torch."""
    heavy = ["gait_sim.plant", "knee_fsm_ic.factory", "pice_tuner.config", "rclpy", "torch", "matplotlib",
             "kneesim.experiments.suite"]
    probe = ("import sys; from kneesim.cli import build_parser; build_parser(); "
             f"print([m for m in {heavy!r} if m in sys.modules])")
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                            timeout=60)
    assert loaded.stdout.strip() == "[]", loaded.stdout + loaded.stderr


def test_the_command_line_s_names_are_the_ones_the_code_builds():
    from knee_fsm_ic.controller_kinds import CONTROLLERS, DETECTORS
    from knee_fsm_ic.detectors import DETECTOR_BUILDERS
    from knee_fsm_ic.settings import ControllerConfig
    from kneesim.cli import build_parser
    from kneesim.experiments.catalog import SEED_EXPERIMENTS, SUMMARIES
    from kneesim.experiments.suite import EXPERIMENTS

    assert tuple(DETECTOR_BUILDERS) == DETECTORS
    assert (*DETECTORS, "reference") == CONTROLLERS
    assert set(ControllerConfig.model_fields["detector"].annotation.__args__) == set(DETECTORS)
    assert list(EXPERIMENTS) == list(SUMMARIES) and set(SEED_EXPERIMENTS) <= set(SUMMARIES)
    parser = build_parser()
    for command in (["walk"], ["tune"]):
        for kind in CONTROLLERS:
            assert parser.parse_args([*command, "--detector", kind]).detector == kind


def test_impedance_settings_are_keyed_by_phase(tmp_path):
    """A controller file whose impedance blocks do not match the phases is refused, naming them."""
    import pytest
    import yaml
    from kneesim_core.config import ConfigError

    from knee_fsm_ic import settings

    data = yaml.safe_load((Path(settings.__file__).parent / "config" / "controller.yaml").read_text())
    data["impedance"]["swx"] = data["impedance"].pop("swe")
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"impedance: .*missing \['swe'\], unknown \['swx'\]"):
        settings.load_controller_config(path)


def test_readme_what_is_where_is_the_layout():
    """The README's "What is where" names every package and every folder of ``kneesim``, and each
    module it names exists in the package of its row."""
    readme = (SRC.parent / "README.md").read_text()
    table = readme.split("## What is where", 1)[1].split("\n\n", 2)[1]
    rows = {m[1]: m[2] for m in re.finditer(r"^\| `src/(\w+)` \| (.*) \|$", table, re.M)}
    assert set(rows) == {p.name for p in SRC.iterdir() if (p / "package.xml").is_file()}
    folders = {p.name for p in (SRC / "kneesim" / "kneesim").iterdir() if (p / "__init__.py").is_file()}
    assert folders == set(re.findall(r"`(\w+)/`", rows["kneesim"]))
    for package, text in rows.items():
        for module in re.findall(r"`(\w+\.py)`", text):
            assert list((SRC / package).rglob(module)), f"{package}: no {module}"
