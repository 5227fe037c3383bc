"""Time limits of the tests that run a benchmark or a zoo command as a subprocess.

They catch a hang, not slowness: on a shared 2-core VM with CPU stolen by its host these commands were seen to
take five times as long as on an idle one (a Ray smoke run past 300 s), so the limits leave that much room.
"""

BENCHMARK_TIMEOUT_S = 1500
