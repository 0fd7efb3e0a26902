# Mac-MAPPO (per-agent actor and individual centralized critic, the Mac-IAICC streams) on box-pushing-10x10: no script cell in the spec (the paper has no PPO); docs/decisions.md (macro-action PPO presets).
# gamma, budget, epsilon schedule, batch (at least 16 episodes), net sizes and critic input are the env's Mac-IAICC preset
# (configs/box-pushing-10x10/mac-iaicc.yaml); the PPO values are PPOConfig's defaults (MAPPO's usual values), not tuned yet.
# Measured with these values: 0 of 20 seeds reach the big box (Mac-IAICC: 10 of the same 20); docs/results.md (10x10 and 14x14 at 20 seeds).
gamma: 0.98
total_episodes: 40000
gae_lambda: 0.95
actor_lr: 0.0005
critic_lr: 0.0005
optimizer: adam
clip_norm: 10.0
clip_eps: 0.2
epochs: 5
minibatches: 1
entropy_coef: 0.01
entropy_coef_end: null
normalize_advantages: true
value_clip: null
value_norm: false
value_norm_beta: 0.99999
train_freq: 32
n_envs: 32
ref_collection: false
eps_start: 1.0
eps_end: 0.01
eps_stable_at: 6000
critic_input: state
actor_mlp: 32
actor_gru: 32
actor_head: 32
critic_mlp: 32
critic_gru: 32
critic_head: 32
critic_mid: 32
eval_freq: 100
eval_episodes: 10
