"""``asv-twin``: the command line of the library: :mod:`.main` (the parser and the entry point),
:mod:`.simulate`, :mod:`.bench`, :mod:`.training`, :mod:`.evaluation` (the commands by group) and
:mod:`.flags` (the flags they share)."""
