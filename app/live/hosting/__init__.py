"""How the server is hosted: trial leases and heartbeats of several workers on one database,
locks across workers, the workers' supervisor, the proxy's configuration, child processes that
die with their parent, readiness notifications."""
