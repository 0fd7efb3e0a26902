# Mac-IAICC (ref MacIAICC, joint-history critic V_i(h)) on warehouse-b: spec algorithms.md section 11, Warehouse actor-critic table, row C, column Mac-IAICC (script label C -> paper Warehouse-B).
# (!) The script runs this cell on OSD-T-v1 (3 mobile robots, 4 agents); the spec (warehouse.md 14.3, 15) fixes Warehouse-B as OSD-T-v0 (2 robots), used here. configs/warehouse-b-3robots/ has the cell on the script's env.
# The row's horizon 250 is the env's own.
# Batches are collected like the reference runner that produced the paper's curves
# (ref_collection, spec 8.2): see docs/decisions.md for why the presets keep it.
gamma: 1.0
total_episodes: 80000
actor_lr: 0.0003
critic_lr: 0.003
train_freq: 4
n_envs: 4
ref_collection: true
c_target_update_freq: 64
n_step_td: 5
c_train_iteration: 1
eps_start: 1.0
eps_end: 0.01
eps_stable_at: 10000
entropy_coef: 0.0
critic_input: history
pg_weight: end
cac_conditional_logprob: false
actor_mlp: 32
actor_gru: 32
actor_head: 32
critic_mlp: 32
critic_gru: 64
critic_head: 32
critic_mid: 32
eval_freq: 100
eval_episodes: 10
