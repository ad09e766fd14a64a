"""Procedural rooms and homes: room types, furniture groups, walls, placement rules, objects, lighting."""
