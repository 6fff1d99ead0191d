"""Issue 21: the house's rules that a grep can check.

- No module outside ``kneesim_core`` spells how many gait phases there are (or the
  impedance array's 4 x 3): every count, shape and per-phase table derives from
  ``kneesim_core.phases``, so adding a phase is a change to the core and to the
  YAML files keyed by phase.
- No algorithm module imports rclpy at module level: only node modules
  (``*_node.py``), the core's ``node_support`` and the ROS tools of ``kneesim`` do.
"""

from __future__ import annotations

import io
import re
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
                 and not p.name.endswith("_node.py") and p.name not in allowed]
    assert not offenders, offenders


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
