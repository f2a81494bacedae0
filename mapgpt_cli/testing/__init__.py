"""Loopback servers for tests, benchmarks and recorded examples; never imported by the package's other layers."""
