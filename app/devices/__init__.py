"""Input devices and robot backends behind two small interfaces."""
