"""The one error root of stereoloc_gym."""


class StereoLocError(Exception):
    """Root of every error the package raises."""
