import os

# Tests run on the CPU, single host device; keep XLA from grabbing every core per test process.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# One persistent compilation cache for the whole test session (gailjax.cache), fresh each run:
# the subprocesses the tests start (CLI, sweeps, notebook kernels) reuse what earlier ones
# compiled, as a user's later commands do.
if "GAILJAX_CACHE_DIR" not in os.environ and not os.environ.get("GAILJAX_NO_CACHE"):
    import tempfile

    os.environ["GAILJAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="gailjax-test-cache-")

from gailjax import cache  # noqa: E402

cache.enable()
