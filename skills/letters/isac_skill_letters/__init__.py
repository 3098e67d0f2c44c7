"""Letters and words for isac-arch (issue 17): the alphabet taught through the arm and labelled by the robot as the
digits are, written on a line as a person writes. See docs/letters.md and :mod:`isac_skill_letters.skill`."""

__all__ = ["alphabet", "layout", "reader", "skill", "teacher"]
