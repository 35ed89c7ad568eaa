"""The CAN rig: CiA 402 drives and the rig's sensor nodes on python-can buses."""
