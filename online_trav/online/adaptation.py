"""What ``online.adapt`` asks of online learning, as answers rather than a name to compare:
which of the two kinds of step it takes, and which kind is the fast one."""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("head", "encoder")  # the two kinds of step, fast and slow


@dataclass(frozen=True)
class Adaptation:
    takes_head_steps: bool
    """Steps of the heads on cached encoder features (the fast path)."""
    takes_encoder_steps: bool
    """Steps of the whole network on replay images (the slow path, or the only one)."""

    @staticmethod
    def of(name: str) -> Adaptation:
        """``two_speed``, ``heads`` or ``full`` (the values ``online.adapt`` allows)."""
        return ADAPTATIONS[name]

    @property
    def two_speed(self) -> bool:
        return self.takes_head_steps and self.takes_encoder_steps

    @property
    def fast_kind(self) -> str:
        """The kind of step that comes often: ``head``, or ``encoder`` when it is the only one."""
        return "head" if self.takes_head_steps else "encoder"


# two_speed takes both kinds of step; heads only head steps (the encoder stays bit-identical);
# full only whole-network steps, as before the fast path existed
ADAPTATIONS = {
    "two_speed": Adaptation(takes_head_steps=True, takes_encoder_steps=True),
    "heads": Adaptation(takes_head_steps=True, takes_encoder_steps=False),
    "full": Adaptation(takes_head_steps=False, takes_encoder_steps=True),
}
