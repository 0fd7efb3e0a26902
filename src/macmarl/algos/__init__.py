"""Learning algorithms; each module exposes ``make_train(config, env)``."""
