import os

# Tests run on the CPU, single host device; keep XLA from grabbing every core per test process.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
