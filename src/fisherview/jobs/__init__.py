"""Jobs: orchestration of the math core with files (run folders), called by the CLI."""
