# A short Mac-Cen-Q run for the README's first command: Box Pushing 6x6 learns in a few hundred
# episodes when training starts early and exploration decays fast. (The paper's presets live in
# configs/<env>/; this one trades their long schedules for a quick, visible result.)
total_episodes: 600
start_train: 50
eps_decay_episodes: 300
buffer_size: 20000
eval_freq: 50
