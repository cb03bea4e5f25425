"""Trials, schedules, recording, metrics, questionnaires, export, plots and studies."""
