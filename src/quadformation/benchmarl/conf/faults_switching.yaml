# quadformation/faults_switching: Paper setup; the graph switches at random between the paper chain, a ring and a chain (a Markov chain, 1 % per control period to each other graph), with 10 % packet loss.
# The keyword arguments of quadformation.make_torchrl_env (docs/env.md, docs/benchmarl.md).
scenario: faults_switching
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
