"""Time-step convergence studies (``simxval converge``): :mod:`.targets` (the case and the engine rows),
:mod:`.extrapolation` (observed orders, Richardson, Romberg), :mod:`.study` (``converge`` and its result) and
:mod:`.presentation` (table, figure, files, console). Nothing is imported here: importing the package stays light."""
