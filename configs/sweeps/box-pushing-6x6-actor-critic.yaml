# Example sweep (macmarl sweep configs/sweeps/box-pushing-6x6-actor-critic.yaml [--ray ADDRESS]):
# Mac-IAC and Mac-IAICC on Box Pushing 6x6 with their paper presets, two critic learning rates,
# 8 seeds in two blocks of 4: 2 methods x 2 learning rates x 2 blocks = 8 jobs, each in
# runs/sweeps/box-pushing-6x6-actor-critic/<env>/<method>/<grid point>/seeds-A-B.
name: box-pushing-6x6-actor-critic
envs: [box-pushing-6x6]
methods:
  - {algo: mac-iac}
  - {label: Mac-IAICC, algo: mac-iaicc}
seeds: 8
block: 4
set: {total_episodes: 10000}
grid:
  critic_lr: [0.003, 0.001]
