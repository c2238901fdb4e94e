"""Running experiments: when two runs are the same (:mod:`.cache`), where they run
(:mod:`.launcher`: this process, warm local worker processes or Dask), and the one
function every command that runs experiments goes through (:func:`.launcher.launch`)."""
