"""Runs: target recording, the servo run with its end rules, metrics and the History."""
