"""The benchmark suite: a registry of entries (:mod:`.registry`, the entries in :mod:`.entries`), one record
format (:mod:`.record`), one timer (:mod:`.timing`), the runner (:mod:`.run`, ``lfnet-bench run``) and the tables of
``docs/benchmarks.md`` made from the runs of record (:mod:`.tables`). ``docs/benchmarks.md`` ("The suite") says how
to add an entry."""
