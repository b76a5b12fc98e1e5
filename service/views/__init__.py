"""What the service shows of a twin: the API view of a revision (:mod:`.twin`), the WebSocket
fan-out (:mod:`.fanout`), the Prometheus metrics (:mod:`.prometheus`) and the live Rerun
recording with its default layout (:mod:`.rerun`, :mod:`.rerun_layout`)."""
