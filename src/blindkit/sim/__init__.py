"""Simulators that render data with ground truth: the multi-storey car park of §IV-A."""
