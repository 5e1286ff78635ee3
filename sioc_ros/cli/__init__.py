"""Entry points for people: the ``sioc`` command, the demo launcher, plots."""
