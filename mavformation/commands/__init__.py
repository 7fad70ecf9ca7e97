"""The ``mavformation`` commands, a module a group: offline (check, simulate, sweep), run, replay
(plot, view); ``cli.py`` parses the arguments and calls them."""
