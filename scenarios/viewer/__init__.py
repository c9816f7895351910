"""Looking at recordings in the real (native) Rerun viewer: headless screenshots."""
