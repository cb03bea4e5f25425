"""Camera video: sources, the frame stamp, WebRTC tracks and per-trial recording (issue 37)."""
