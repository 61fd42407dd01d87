"""Moved to `sinus_bringup.analysis.summary`. This old path stays only for the batch engine
(`sinus_bringup.batch`) and the node packages' tests until they import the new one
(issue 13); nothing in sinus_bringup imports it."""

from sinus_bringup.analysis.summary import *  # noqa: F403
