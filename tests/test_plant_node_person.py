"""The plant node's ``person`` parameter (issue 19): the reactive person runs in the node, a bad
name stops it at start with an error naming the parameter. Runs the real node as a process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from kneesim_core.node_support import EXIT_BAD_PARAMETERS

BIN = Path(sys.executable).parent


def _run_plant(*overrides: str) -> subprocess.CompletedProcess:
    domain = 1 + (os.getpid() * 7 + 13) % 100
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    argv = [str(BIN / "kneesim-plant"), "--ros-args", "-p", "wait_for_nodes:=''", "-p", "mode:=realtime",
            "-p", "settle_s:=0.0", "-p", "duration_s:=0.3", "-p", "stop_on_fall:=false"]
    for override in overrides:
        argv += ["-p", override]
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)


def test_the_node_steps_the_reactive_person() -> None:
    result = _run_plant("person:=reactive")
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "stepping AB1 on treadmill, reactive person, realtime" in output


def test_the_node_steps_the_reflex_person() -> None:
    result = _run_plant("person:=reflex")
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "stepping AB1 on treadmill, reflex person, realtime" in output


def test_an_unknown_person_stops_the_node_naming_the_parameter() -> None:
    result = _run_plant("person:=puppet")
    assert result.returncode == EXIT_BAD_PARAMETERS, result.stdout + result.stderr
    assert "parameter person: 'puppet' is not one of scripted, reactive, reflex" in result.stderr
    assert "Traceback" not in result.stderr
