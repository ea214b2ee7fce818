"""Sweeps over tasks, settings and seeds (:mod:`.spec`), the executors they run on
(:mod:`.executor`: local processes or Ray) and the runner with its table (:mod:`.runner`)."""
