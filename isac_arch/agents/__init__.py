"""The agents of the ISAC architecture, one module each; the config names which run (``[agents.*]``)."""
