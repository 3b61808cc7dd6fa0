"""The four rov-autonomy services (Frigg, Njord, Verdandi, the VSLAM obstacle feed) and the `rov` CLI."""
