"""The twin's work off the event loop: when each vessel's pass is due (:mod:`.scheduler`), the
worker that runs and publishes them (:mod:`.worker`), what crosses the process boundary
(:mod:`.jobs`), what the compute processes run (:mod:`.passes`), the executors (process pool or
Ray actors, :mod:`.ray_executor`), readiness, AIS obstacles and fault injection."""
