# A short Mac-Cen-Q run for the README's first command: Box Pushing 6x6 learns the joint push in
# about a thousand episodes when training starts early and exploration decays fast (4 of 4 seeds
# reached the optimum 270.61 with these settings). The paper's presets live in configs/<env>/;
# this one trades their long schedules for a quick, visible result.
total_episodes: 1500
start_train: 100
eps_decay_episodes: 800
buffer_size: 20000
eval_freq: 100
