# RWSC-MOC: parameters of the three nodes of a landing (ROS 2 parameter file).
#   ros2 run lander_guidance sim_node --ros-args --params-file config/rwsc_moc.yaml [-p initial_state:=[...]]
# The simulator steps in lockstep with the guidance node and starts once the guidance and the recorder node
# are connected. lander run and lander campaign start the nodes with this file and set the run's own values
# (initial state, clock mode, model, output, start-up timeout) with -p after it.
sim_node:
  ros__parameters:
    problem: rwsc-moc
    clock_mode: lockstep
    control_rate_hz: 100.0
    physics_dt_s: 0.001
    control_timeout_s: 1.0
    control_timeout_action: wait  # lockstep: send the state again until its control comes (docs/faults.md)
    startup_timeout_s: 30.0
    min_state_subscribers: 2  # dnn_node and recorder_node
    min_episode_subscribers: 1  # recorder_node
    publish_clock: false
dnn_node:
  ros__parameters:
    problem: rwsc-moc
    model_dir: ''  # the shipped model of the problem
    trigger: state  # lockstep: answer each state at once
    rate_hz: 100.0
    state_timeout_s: 1.0
    envelope_scale: 3.0
    envelope_sigmas: 4.0
    min_control_subscribers: 2  # sim_node and recorder_node
recorder_node:
  ros__parameters:
    output: landing.mcap
    topics: [/lander/state, /lander/control, /clock, /lander/episode]
