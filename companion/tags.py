"""The AprilTag family the targets carry: tag36h11 (its ids are 0..586). The configuration's ``target_tag_id``
and the scenario's targets are checked against it; the detector decodes that family."""

__all__ = ["TAG36H11_COUNT"]

#: Number of ids in the tag36h11 family.
TAG36H11_COUNT = 587
