"""Platform control service: Eq. 8–21 on the Segway, wheel commands scaled by w_mobile (Eq. 1)."""
