"""``exo``: the command line, a thin dispatcher over the packages."""
