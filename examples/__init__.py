"""The example building (``building.ifc``, made by ``building.py``), its scenario and the
documented queries, installed as package data so ``bimloc demo`` runs from any install."""
