"""Name checks shared by the suite loader and the cells."""

from __future__ import annotations

from stereoloc_gym.optimizers.registry import get_factory


def check_optimizer_name(name: str) -> None:
    """Raise ``ValueError`` (the registry's message) unless ``name`` can be built."""
    from stereoloc_gym import optimizers

    prefix, sep, _ = name.partition(":")
    if sep:
        if prefix not in optimizers.prefixes():
            raise optimizers.UnknownOptimizerError(
                f"unknown optimizer family {prefix!r} in {name!r}; families: "
                f"{', '.join(optimizers.prefixes()) or 'none'}"
            )
        return

    get_factory(name)

