"""The evaluation core: settings (:mod:`.config`), components and methods
(:mod:`.components`), experiment files (:mod:`.experiment`), the one mission loop
(:mod:`.mission`), map metrics (:mod:`.metrics`) and provenance (:mod:`.provenance`).

The core never imports a study or the CLI (``tests/test_architecture.py``). Importing this
package imports nothing.
"""
