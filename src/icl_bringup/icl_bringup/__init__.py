"""Parameters, launch file, MCAP recorder, instruct CLI, demo runner and the icl command."""
