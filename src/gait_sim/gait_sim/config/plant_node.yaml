# Parameters of the plant node (gait_sim.plant_node; descriptors and ranges there).
# `kneesim launch` overrides subject, task, seed, mode and wait_for_nodes.
plant:
  ros__parameters:
    subject: AB1
    task: treadmill
    seed: 0
    person: scripted          # scripted | reactive (gait_sim.person) | reflex (gait_sim.reflex)
    mode: lockstep            # lockstep | realtime
    rate_hz: 1000.0           # sample and physics rate [Hz]
    duration_s: 0.0           # simulated seconds to run, 0 = until shut down
    clock_decimation: 10      # /clock at rate_hz / 10 = 100 Hz: the nodes' sim time, not the control clock
    command_timeout_s: 0.5    # lockstep: wall-clock wait per command before holding the last one [s]
    controller_lost_s: 2.0    # lockstep: commands missing this long -> 0 Nm and a fault [s]
    wait_for_nodes: fsm_ic
    startup_timeout_s: 60.0
    settle_s: 1.5             # > the recorder's discovery period, so it records from the first sample
    stats_path: ""
    stop_on_fall: true        # a fall ends the run: the plant exits with code 3
    gc: freeze                # freeze | default: gc.freeze() after start-up, collections skip its objects
