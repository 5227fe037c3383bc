"""The shared runner of the benchmarks: run specs, the model factory, the run cache, executors, tables and plots.

- :mod:`~benchmarks.runner.specs`: what a run is (:class:`~benchmarks.runner.specs.RunSpec`) and the methods;
- :mod:`~benchmarks.runner.models`: the env and model factory and :func:`~benchmarks.runner.models.run`;
- :mod:`~benchmarks.runner.cache`: the cache key and loading/storing cached results;
- :mod:`~benchmarks.runner.saved_models`: the trained models kept beside the results, and more episodes of them;
- :mod:`~benchmarks.runner.executors`: running the missing runs in local processes or as Ray tasks;
- :mod:`~sb3_adherence.envs.lane_change.recommenders` (in the library, for the study's advice too): the recommenders
  that need no learning (constant and scripted advice);
- :mod:`~benchmarks.runner.tables`, :mod:`~benchmarks.runner.plots`, :mod:`~benchmarks.runner.stats`: reports;
- :mod:`~benchmarks.runner.rule_comparison`: the rules' rows in the reports, and a learned method against the best;
- :mod:`~benchmarks.runner.cli`: the shared command-line options and the end of a resumable benchmark;
- :mod:`~benchmarks.runner.dynamic_runs`: the dynamic-compliance runs, read by two experiments.
"""
