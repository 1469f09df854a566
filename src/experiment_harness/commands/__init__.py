"""The command-line programs: `scripts/<name>.py` in a checkout, `khepera-<name>` (or
`python -m experiment_harness.commands.<name>`) once installed. Each module has `main(argv)`."""
