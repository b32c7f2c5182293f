"""The workflow's steps: one module per Snakemake rule, named as the rule, each with one
``main(options, *, <input paths>, <output paths>, log=None)``.

``options`` is the mapping the rule's ``params.options`` gives (the dataset's name and the
config sections the step reads, with the seed where the step draws random numbers); the
paths are the rule's named inputs and outputs. With ``log`` (the job's log file) the step
runs under :func:`descloc.utils.logs.step_logging`: everything it prints goes to the log, a
known input problem ends it with one line, a bug with its traceback in the log. Without
``log`` (a direct call, as in the tests) exceptions reach the caller.

The steps compose the library (``descloc.datasets``, ``sfm``, ``mvs``, ``pointcloud``,
``features3d``, ``matching``, ``localization``, ``evaluation``); they hold no algorithm.
"""
