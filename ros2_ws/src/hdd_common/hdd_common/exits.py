"""The exit codes of every node and script (``README.md``, "Exit codes")."""

EXIT_OK = 0
EXIT_FAILURE = 1
"""A run-time failure: a timeout, a failed node, a port in use, a bag whose recording or replay
failed or that holds no sample to analyse."""
EXIT_USAGE = 2
"""A bad flag, parameter, value, path or file: an unreadable, damaged or unfinished bag is a
bad file."""
EXIT_INTERRUPTED = 130
"""Stopped by SIGINT or SIGTERM (128 + SIGINT, as a shell reports it)."""
