"""The transports that carry the wire formats: the ``asr_zenoh`` CAN bus and the choice of
bus, the MAVLink link, and the Zenoh session's config and credentials."""
