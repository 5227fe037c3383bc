# The built-in example study (python -m sb3_adherence.study serve --example): a short block driving alone and one
# with the advice of a shipped scripted recommender, in an order drawn per participant.
study: example
consent: |
  This is a short example of a driving study (about two minutes). You drive a simulated car with the keyboard:
  in one block alone, in the other with a recommendation. We record your participant code and what you do
  (the keys, their timing and the traffic), nothing else: no name, no address, no other personal data.
  You may stop at any time by closing the tab. Press "I agree" to take part.
instructions: |
  You drive the green car on a four-lane road towards an intersection, where you go straight on: the two right
  lanes (orange) turn right, so end in one of the two left lanes. Each second you decide: left arrow = change to
  the left lane, up arrow = keep your lane, right arrow = change to the right lane. Some blocks show a
  recommendation (magenta); you may follow it or not. P pauses and resumes.
randomize_block_order: true
blocks:
  - name: alone
    advice: none
    episodes: 1
    first_seed: 900000
  - name: advice
    advice: {rule: fastest_straight_lane}
    episodes: 1
    first_seed: 900100
