"""What talks to the asv-twin service over HTTP, one module each:

``gateway`` the httpx client (sync and async: retries, batches, refusals as ServiceError);
``nmea`` the NMEA 0183 gateway (``sentences``, ``sources``, ``gateway``) and ``ais`` its AIS
targets; ``simulated_vessel`` and ``fleet`` vessels that sail on twin_core's physics and post their
telemetry; ``synthetic_track`` cheap telemetry for load; ``local_service`` the service as a child
process on loopback; ``cli`` their ``asv-twin`` commands; ``constants`` the numbers they share.
"""
