"""The wire: CANopen CiA 301/402 object dictionary, cyclic codecs, transports, bus timing, DBC.

Imports nothing of the project. ``bus.codecs`` and ``bus.cob_id`` are light; the object
dictionary (``bus.object_dictionary``) pulls in the ``canopen`` package and is used at start-up.
"""
