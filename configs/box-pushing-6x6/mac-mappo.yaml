# Mac-MAPPO (per-agent actor and individual centralized critic, the Mac-IAICC streams) on box-pushing-6x6: no script cell in the spec (the paper has no PPO); docs/decisions.md (macro-action PPO presets).
# gamma, budget, epsilon schedule, net sizes and critic input are the env's Mac-IAICC preset (configs/box-pushing-6x6/mac-iaicc.yaml);
# the update is PPO's (5 epochs, ratio clip 0.2) on 256 episodes per batch with one-step advantages (gae_lambda 0), raw advantages
# and Mac-IAICC's rates: MAPPO's usual values (gae_lambda 0.95, normalized advantages, 32 episodes) lose the big box (docs/results.md, session 28).
# entropy_coef 0.01 (session 32): 17 / 20 seeds at the bar against 14 / 20 without the bonus (docs/results.md, session 31).
gamma: 0.98
total_episodes: 40000
gae_lambda: 0.0
actor_lr: 0.0003
critic_lr: 0.003
optimizer: adam
clip_norm: 10.0
clip_eps: 0.2
epochs: 5
minibatches: 1
entropy_coef: 0.01
entropy_coef_end: null
normalize_advantages: false
value_clip: null
value_norm: false
value_norm_beta: 0.99999
train_freq: 256
n_envs: 256
ref_collection: true
eps_start: 1.0
eps_end: 0.01
eps_stable_at: 4000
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
