"""Trials coming into memory: new trials and their rooms, recovery after a restart, revival
after a refused commit, takeover and handover between workers (the manager's parts)."""
