# quadformation/faults_jitter: Paper setup; each neighbour link has its own delay, drawn from 0-30 ms at reset, and loses 10 % of its packets.
# The keyword arguments of quadformation.make_torchrl_env (docs/env.md, docs/benchmarl.md).
scenario: faults_jitter
# Episode length in control steps (30 s at 100 Hz, the scenario's own); also the
# evaluation horizon. null: the scenario's duration / control period.
max_cycles: 3000
action_mode: acceleration
inner_loop: finite_time
reward_mode: team
formation_weight: 1.0
centroid_weight: 1.0
effort_weight: 0.0
crash_penalty: 10.0
reward_shape: linear
error_scale: 1.0
absolute_observations: false
acceleration_scale: 40.0
