"""Whole experiment chains: data, training, evaluation and a report, one command each."""
