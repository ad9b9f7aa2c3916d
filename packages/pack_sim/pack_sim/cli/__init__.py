"""Command-line entry points of pack_sim."""
