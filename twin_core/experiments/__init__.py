"""The paper's experiments as output: Tables 1-5 (:mod:`.paper_tables`), figures (:mod:`.plotting`),
``asv-twin report`` (:mod:`.report`) and the NMPC speed benchmark (:mod:`.nmpc_benchmark`)."""
