"""Shared pieces of rov-autonomy: message schemas, codec, keys, scenario and vehicle models, zenoh helpers."""
