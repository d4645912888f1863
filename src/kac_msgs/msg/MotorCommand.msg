# Turning direction of each joint motor of the crawling robot for the next control step.

std_msgs/Header header              # stamp: sim time the command was computed at
uint64 step                         # CrawlerState.step this command answers (lockstep pairing)
int8[] direction                    # [arm, hand]: +1 or -1 each; any other size or value is rejected
