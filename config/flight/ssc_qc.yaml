# SSC-QC: the DNN's corrections for flight under the problem's default dispersion set
# (lander_guidance.learning.flight_options; RESULTS.md, "Where issue 14's targets stand"), given after the
# problem's own file:
#   ros2 run lander_guidance dnn_node --ros-args --params-file config/ssc_qc.yaml \
#       --params-file config/flight/ssc_qc.yaml
# The filter and the thrust estimate are designed for the default set, the compensated delay is its latency
# plus delay: a vehicle with other errors needs its own set (a YAML file, docs/robustness.md).
# The bare network holds the targets here: every correction off.
dnn_node:
  ros__parameters:
    compensated_delay_s: 0.0
    navigation_filter: ''
    thrust_estimate: ''
    terminal_radius_tu: 0.0
    terminal_reach_s: 0.0
    terminal_reach_pace_s: 0.0
    thrust_margin: 0.0
    thrust_margin_rule: stateless
    fallback_model: ''
    fallback_radius_tu: 0.0
    fallback_window_s: 0.0
