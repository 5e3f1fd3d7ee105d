"""Experiments: specs (:mod:`.spec`), the runner (:mod:`.runner`) and where chunks run
(:mod:`.executors`). Above the numerical core and the run-directory format; never
imports matplotlib or click."""
