# Mac-CAC on Box Pushing 6x6 with 32 episodes per update instead of the script cell's 2: 18 / 20 seeds
# reach the big box (243.8 +- 16.5 at 40,000 episodes) where the script cell gives 11 / 20, and the
# authors' code on the script cell 4 / 20 (docs/results.md, "The paper's seed count" and "Learning parity").
# Use: macmarl train box-pushing-6x6 mac-cac --config configs/tuned/box-pushing-6x6-mac-cac-batch32.yaml
extends: box-pushing-6x6/mac-cac
train_freq: 32
n_envs: 32
