class StereoLocError(Exception):
    """Root of every error the package raises."""
