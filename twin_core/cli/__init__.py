"""``asv-twin``: the command line of the library (:mod:`.main`) and its identifier commands."""
