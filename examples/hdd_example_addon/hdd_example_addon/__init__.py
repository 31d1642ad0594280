"""An example add-on package for hdd-servo-ros (``docs/extending.md``)."""
