"""The synthetic VSLAM feed: closest obstacle within range."""
