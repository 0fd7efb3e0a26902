# Mac-CAC on warehouse-c: spec algorithms.md section 11, Warehouse actor-critic table, row D, column Mac-CAC (script label D -> paper Warehouse-C).
# Batches are collected like the reference runner that produced the paper's curves
# (ref_collection, spec 8.2): see docs/decisions.md for why the presets keep it.
gamma: 1.0
total_episodes: 80000
actor_lr: 0.0003
critic_lr: 0.003
train_freq: 8
n_envs: 8
ref_collection: true
c_target_update_freq: 64
n_step_td: 3
c_train_iteration: 1
eps_start: 1.0
eps_end: 0.01
eps_stable_at: 10000
entropy_coef: 0.0
critic_input: history
pg_weight: end
cac_conditional_logprob: false
actor_mlp: 32
actor_gru: 64
actor_head: 32
critic_mlp: 32
critic_gru: 64
critic_head: 32
critic_mid: 32
eval_freq: 100
eval_episodes: 10
