"""Reference implementations that tests and benchmarks compare the fast code against."""
