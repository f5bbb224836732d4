"""The one typed scenario (``scenario``) and the factories that turn it into core objects
(``build``). Every default lives in ``scenario``'s dataclasses."""
