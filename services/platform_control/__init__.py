"""Platform control service (issue 6): Eq. 8–21 on the Segway, wheel commands scaled by w_mobile (Eq. 1)."""
