"""Request and response bodies of API v1, one module per resource (:mod:`.vessels`,
:mod:`.telemetry`, :mod:`.twin`, :mod:`.targets`, :mod:`.tokens`, :mod:`.whatif`) and what they
share (:mod:`.common`: limits, positions, refusals, pages)."""
