# Parameters of the pice_policy_server node (pice_tuner.policy_server_node).
pice_policy_server:
  ros__parameters:
    tuner_config: ""              # "" = the packaged preset tuner_preset
    tuner_preset: seed            # seed (the seed's method) | calibrated (config/tuner-calibrated.yaml)
    seed: 0                       # random initial policies and exploration noise
    initial_policy: ""            # policy bank .npz ("" = random, or pre-trained on offline_data)
    offline_data: ""              # pice-samples/1 .npz for offline training (start-up and the service;
                                  # "": the service trains on the samples received so far)
    save_path: ""                 # save the bank here on exit
