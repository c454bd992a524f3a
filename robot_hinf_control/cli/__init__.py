"""Command-line tools: run_experiment, analyze_bag."""
