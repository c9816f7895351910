"""The core: a scenario as data, its files, the plan, the runner, outputs, the CLI."""
