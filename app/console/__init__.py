"""The experimenter console: accounts and login sessions, studies, monitor, actions."""
