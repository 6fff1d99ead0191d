"""Issue 21, point 5: fsm_ic publishes the impedance bounds it enforces (latched), and the update node
clips to those, not to its own copy of the controller file. Real node processes, as the other graph tests."""

from __future__ import annotations

import signal
import subprocess

import numpy as np
import yaml
from knee_fsm_ic.settings import DEFAULT_CONFIG_PATH, load_controller_config
from kneesim_core.codecs import decode_bounds
from test_graph_bad_input import BIN, FSM_IC, Peer, domain_id, env_for, start, stop

from kneesim_core import contract as c


def test_update_node_takes_the_bounds_fsm_ic_enforces(tmp_path) -> None:
    # fsm_ic runs on a controller file whose damping bound differs from the packaged one, which is
    # all the update node could read if it still loaded the file itself.
    data = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    data["impedance_bounds"]["damping_nms_per_deg"] = [0.0, 0.25]
    config = tmp_path / "controller.yaml"
    config.write_text(yaml.safe_dump(data))
    enforced = load_controller_config(config).impedance_bounds.to_bounds().as_array()
    assert not np.array_equal(enforced, load_controller_config().impedance_bounds.to_bounds().as_array())

    env = env_for(domain_id(40))
    fsm = start([*FSM_IC, "-p", f"controller_config:={config}"], env)
    peer = Peer(domain_id(40))
    update, update_log = None, tmp_path / "impedance_update.log"
    expected = f"bounds {enforced.tolist()}"
    try:
        received = peer.listen(c.IMPEDANCE_BOUNDS)
        assert peer.spin_until(lambda: received, timeout=90), "no latched /knee/impedance_bounds"
        msg = received[-1]
        assert [d.label for d in msg.layout.dim] == [label for label, _ in c.BOUNDS_DIMS]
        np.testing.assert_array_equal(decode_bounds(msg), enforced)
        # Started after fsm_ic has published: the latched bounds still reach it. Its log says which
        # bounds it clips to once its loop starts (a file: an unread pipe could block the node).
        with open(update_log, "w") as log:
            update = subprocess.Popen([str(BIN / "kneesim-impedance-update")], env=env, stdout=log,
                                      stderr=subprocess.STDOUT, text=True)
        peer.spin_until(lambda: expected in update_log.read_text() or update.poll() is not None, timeout=120)
    finally:
        if update is not None:
            update.send_signal(signal.SIGINT)
            update.wait(timeout=30)
        rc_fsm, out_fsm = stop(fsm)
        peer.close()
    out_update = update_log.read_text()
    assert expected in out_update, out_update[-2000:]
    assert "Traceback" not in out_update + out_fsm
