# geometry: targets added by the geometry work.
