"""Benchmarks that print their figures (``vunet-gym bench world|data|shield``)."""
