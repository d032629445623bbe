"""GMTI target tracks: the feed's record format, its parser and the track table."""
