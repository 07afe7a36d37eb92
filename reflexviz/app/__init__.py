"""The web app (viser) and the live session it is a view on."""
