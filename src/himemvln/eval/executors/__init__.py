"""Where a run's episodes execute: ``local`` (processes on this machine, :mod:`.local`) or
``ray`` (actors on a Ray cluster, :mod:`.ray_actors`), both through :mod:`.worker`. An executor
yields episode lines; the runner alone writes them, so resume, provenance and the
errored-episode rules do not depend on the executor."""
