"""What people look at: figures (:mod:`.figures`), the study's report (:mod:`.report`) and files
for OVITO and ParaView (:mod:`.export`). Reads the store and the analyses, never an engine."""
