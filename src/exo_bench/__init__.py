"""Benchmarks: the bench suite, its floors (ping-pong, numpy loop), the soak, the graph profile."""
