"""The operator station (issue 14): a web page served by its own process, a zenoh client like the
services. ``state`` and ``commands`` are pure; ``bridge`` is the only zenoh code; ``server`` is FastAPI;
``replay`` plays a finished run's log through the same page; the page is ``static/`` (plain ES modules)."""
