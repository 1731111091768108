"""Pure geometry: SE(3) helpers, Euler angles, cameras, PnP. No file I/O here."""
