"""The home hub: ``limbkin serve`` on an MQTT broker (:mod:`.hub`), its configuration
(:mod:`.config`), one wearer's ordered stream and checkpoints (:mod:`.wearer`), the
embedded store (:mod:`.store`) and ``limbkin replay`` (:mod:`.replay`).  docs/service.md
is the user's guide; docs/deploy.md the broker and the machine."""
