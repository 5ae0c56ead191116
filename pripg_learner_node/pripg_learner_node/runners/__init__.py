"""The training loop: the runner, its update thread, step times, metrics and the resume checkpoint."""
