"""The roof: the ``ddfg`` command and the launchers that wire the services into processes
(local, processes, Ray). Nothing below imports it."""
