"""The registered benchmarks, one module each (:mod:`lfnet.bench.registry` finds every module here that defines
``BENCHMARK``). ``lfnet-bench list`` prints them."""
