"""Helpers several tool jobs share: statistics, atomic writes, argument parsing, policy loading, dataset batches."""
